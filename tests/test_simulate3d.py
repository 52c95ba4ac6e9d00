"""jaxemu.simulate on 3-D scenarios (docs/model.md section 14) against an independent plain-NumPy
implementation of the model contract's section 14 (`tests/_reference3d.py`, written from the
contract without reading jaxemu), in float64.

Tolerances: states 1e-9 m / rad and sticks 1e-9 rad (measured 1e-13 and 3e-15: the two
implementations differ only by rounding); thrusts 1e-8 relative (measured 2.5e-11 N on ~1e3 N).
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from _reference3d import (helicopter3d_rhs, replay_3d, rk4, simulate_reference_3d,
                          spec_params_3d)

COORDS = ("x", "y", "z", "phi", "theta", "psi")
STICKS = ("delta_coll", "delta_roll", "delta_pitch", "delta_yaw")
CASE = (-60.0, np.pi / 10, -np.pi / 12, 5.0)      # z0, phi0, pitch0, tf: 6|z0|/tf^2 = 14.4 m/s^2


def _gains(mode):
    g = je.default_gains_3d(mode)
    if mode == "literal":
        return g._replace(d=1e-6, d1=0.1, d2=0.2)
    return g._replace(d=0.01, d1=0.1, d2=0.2, ki_yaw=0.1, kd_pitch=0.1)


@pytest.mark.parametrize("mode, inversion", [("paper", "linear"), ("paper", "coupled"),
                                             ("literal", "linear"), ("feedback", "coupled")])
def test_agrees_with_an_independent_implementation(x64, params, mode, inversion):
    g = _gains(mode)
    r = je.simulate(je.landing_trajectory_3d(*CASE), g, params, mode=mode, inversion=inversion)
    ref = simulate_reference_3d(*CASE, list(g), mode, inversion, spec_params_3d("paper"))
    assert int(r.status) == 0
    for c in COORDS:
        for s in "sh":
            np.testing.assert_allclose(getattr(r, f"{c}_{s}"), ref[f"{c}_{s}"], rtol=0,
                                       atol=1e-9, err_msg=f"{c}_{s}")
    for k in STICKS + tuple(f"{k}ref" for k in STICKS):
        np.testing.assert_allclose(getattr(r, k), ref[k], rtol=0, atol=1e-9, err_msg=k)
    for k in ("f1", "f2", "f3", "f4", "n_yaw"):
        np.testing.assert_allclose(getattr(r, k), ref[k], rtol=1e-8, atol=1e-8, err_msg=k)
    # the case moves every channel (so the comparison is not of zeros)
    assert np.ptp(np.asarray(r.theta_h)) > 0.05 and np.ptp(np.asarray(r.psi_h)) > 1e-3


@pytest.mark.parametrize("mode, inversion", [("feedback", "coupled"), ("paper", "linear")])
def test_spacecraft_reference_replays_through_the_independent_plants(x64, mode, inversion):
    """reference="spacecraft" (the project's inversion, no outside formula to compare with):
    its recorded thrusts and sticks, replayed through the independent plants, give its states
    (mars preset: a yaw-torque limit and thrusts clipped at 0)."""
    p = je.mars_params()
    g = _gains(mode) if mode == "feedback" else je.default_gains_3d(mode)   # (D terms of
    # _gains drive paper mode past pi/2 on the Mars preset: a replay of a failed run)
    r = je.simulate(je.landing_trajectory_3d(*CASE), g, p, mode=mode,
                    inversion=inversion, reference="spacecraft")
    assert int(r.status) == 0 and bool(np.all(np.isfinite(np.asarray(r.z_h))))
    thrust = np.stack([np.asarray(getattr(r, k)) for k in ("f1", "f2", "f3", "f4", "n_yaw")], 1)
    sticks = np.stack([np.asarray(getattr(r, k)) for k in STICKS], 1)
    xs0 = np.array([float(a[0]) for a in r.spacecraft])
    xh0 = np.array([float(a[0]) for a in r.helicopter])
    # the Mars preset's thrust floor binds (thrusts clipped at f_min = 0 N on most steps: the
    # replay covers the clipped inputs, which the law and the emulator's integrals saw)
    assert np.sum(thrust[:, :4] <= p.f_min) > 100 and np.all(thrust[:, :4] >= p.f_min)
    assert np.all(np.abs(thrust[:, 4]) <= p.n_max)
    xs, xh = replay_3d(xs0, xh0, thrust, sticks, spec_params_3d("mars"))
    np.testing.assert_allclose(np.stack([np.asarray(a) for a in r.spacecraft], 1), xs, atol=1e-9)
    np.testing.assert_allclose(np.stack([np.asarray(a) for a in r.helicopter], 1), xh, atol=1e-9)


def test_spacecraft_reference_tracks_better_than_the_desired_one(x64, params):
    """Feedback with the spacecraft's own motion inverted (what the emulator can see) tracks
    the spacecraft closer than the desired trajectory's inversion, every channel (measured:
    0.08-0.15x). 5 s, as the independent-implementation tests above: the same programs."""
    tr = je.landing_trajectory_3d(-45.0, np.pi / 10, np.pi / 12, 5.0)
    g = je.default_gains_3d("feedback")
    des = je.tracking_errors(je.simulate(tr, g, params, mode="feedback", inversion="coupled"))
    sc = je.tracking_errors(je.simulate(tr, g, params, mode="feedback", inversion="coupled",
                                        reference="spacecraft"))
    for k in ("max_ez", "max_ephi", "max_etheta", "max_epsi"):
        assert float(getattr(sc, k)) < 0.5 * float(getattr(des, k)), k
    assert float(sc.max_ez) < 0.05


def test_batched_equals_one_by_one_and_streaming_equals_stored(x64, params):
    z0 = jnp.array([-60.0, -40.0])
    tf = jnp.array([5.0, 4.0])
    tr = je.landing_trajectory_3d(z0, jnp.array([0.2, -0.1]), jnp.array([-0.1, 0.15]), tf)
    g = je.default_gains_3d("feedback")
    kw = dict(mode="feedback")
    batch = je.simulate(tr, g, params, **kw)
    one = je.simulate(je.landing_trajectory_3d(-40.0, -0.1, 0.15, 4.0), g, params, **kw)
    n1 = one.t.shape[0]
    np.testing.assert_allclose(batch.z_h[1, :n1], one.z_h, atol=1e-12)
    assert not bool(batch.valid[1, n1]) and bool(batch.valid[1, n1 - 1])
    stored = je.tracking_errors(batch)
    streamed = je.streaming_errors(tr, g, params, **kw)
    assert isinstance(streamed, je.TrackingErrors3D)
    for k in ("max_ez", "rms_ez", "max_ex", "max_ey", "max_ephi", "max_etheta", "rms_epsi",
              "max_ehor", "mse_stick_rate", "min_thrust", "max_pitch_h"):
        np.testing.assert_allclose(getattr(streamed, k), getattr(stored, k), rtol=1e-10,
                                   err_msg=k)


def test_jit_vmap_grad_through_the_3d_loop_matches_finite_differences(x64, params):
    """jit(vmap(grad)) over gain points against central differences of the same loss."""
    tr = je.landing_trajectory_3d(-20.0, 0.2, -0.15, 1.5)

    def loss(k):                      # k = (kd_pitch, k_yaw)
        g = je.default_gains_3d("feedback")._replace(kd_pitch=k[0], k_yaw=k[1])
        m = je.streaming_errors(tr, g, params, mode="feedback", n_steps=150)
        return m.mse["etheta"] + m.mse["epsi"]

    h = 1e-5
    pts = jnp.array([[0.2, 1.0], [0.1, 2.0]])
    grads = jax.jit(jax.vmap(jax.grad(loss)))(jnp.concatenate([pts, pts]))
    vloss = jax.jit(jax.vmap(loss))
    for i in range(2):
        e = jnp.zeros(2).at[i].set(h)
        f = vloss(jnp.concatenate([pts + e, pts - e]))
        fd = (f[:2] - f[2:]) / (2 * h)
        np.testing.assert_allclose(grads[:2, i], fd, rtol=1e-5)
        assert bool(jnp.all(jnp.abs(grads[:2, i]) > 0))


@je.component
class HalfFeedback:
    """A user's 3-D stick law: the built-in feedback law with half its pitch and yaw PID."""
    gains: je.Gains3D

    def init(self, params, model):
        return je.FeedbackLaw3D(self.gains).init(params, model)

    def step(self, state, obs):
        g = self.gains
        half = g._replace(k_pitch=g.k_pitch / 2, kd_pitch=g.kd_pitch / 2, k_yaw=g.k_yaw / 2,
                          kd_yaw=g.kd_yaw / 2)
        return je.FeedbackLaw3D(half).step(state, obs)


def test_user_law_in_3d_reproduces_the_built_in_one(x64, params):
    tr = je.landing_trajectory_3d(*CASE)
    g = je.default_gains_3d("feedback")
    half = g._replace(k_pitch=0.5, kd_pitch=0.1, k_yaw=0.5, kd_yaw=0.1)
    mine = je.simulate(tr, g, params, mode=HalfFeedback(g))
    built = je.simulate(tr, half, params, mode="feedback")
    np.testing.assert_allclose(mine.theta_h, built.theta_h, rtol=0, atol=1e-12)
    np.testing.assert_allclose(mine.psi_h, built.psi_h, rtol=0, atol=1e-12)


@je.component
class DelayedController:
    """A stateful 3-D landing controller: the extended Eq. 6, its thrusts held one step."""
    inner: je.TrajectoryController3D

    def init(self, x_s0, params):
        return self.inner(0.0, x_s0, params)

    def step(self, state, t, x_s, params):
        return self.inner(t, x_s, params), state


def test_user_controllers_plain_and_stateful(x64, params):
    tr = je.landing_trajectory_3d(*CASE)
    g = je.default_gains_3d("feedback")
    ctrl = je.trajectory_controller_3d(je.HeldTrajectory3D.for_steps(tr, 0.01))
    base = je.simulate(tr, g, params, mode="feedback")
    plain = je.simulate(tr, g, params, mode="feedback", controller=lambda t, x, p: ctrl(t, x, p))
    np.testing.assert_allclose(plain.z_s, base.z_s, rtol=0, atol=1e-12)   # two programs
    held = je.simulate(tr, g, params, mode="feedback", controller=DelayedController(ctrl),
                       reference="spacecraft")
    np.testing.assert_allclose(held.f1[1:], np.asarray(
        [ctrl(t, je.SpacecraftState3D(*(a[k] for a in held.spacecraft)), params)[0]
         for k, t in enumerate(held.t[:-2])]), rtol=1e-12)
    assert 0 < float(jnp.max(jnp.abs(held.z_s - base.z_s))) < 1.0


@je.component
class TwoSticks(HalfFeedback):
    """A 3-D law that returns only the collective and roll sticks."""

    def step(self, state, obs):
        state, sticks = super().step(state, obs)
        return state, sticks[:2]


@pytest.mark.parametrize("call, err, match", [
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), je.default_gains("paper"), p),
     TypeError, r"Gains3D.*planar gains"),
    (lambda p: je.simulate(je.paper_trial(1), je.default_gains_3d("paper"), p), TypeError,
     r"3-D gains"),
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), je.default_gains_3d("paper"), p,
                           mode="paper", track="position", reference="spacecraft",
                           inversion="coupled"), ValueError, 'needs mode="feedback"'),
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), je.default_gains_3d("paper"), p,
                           adapt="disturbance"), ValueError, "not available in 3-D"),
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), je.default_gains_3d("paper"), p,
                           controller=lambda t, x, q: (1.0, 1.0)), ValueError,
     r"\(F1, F2, F3, F4, N\), got 2"),
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), je.default_gains_3d("paper"), p,
                           mode="paperr"), ValueError, "3-D stick laws"),
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), None, p,
                           mode=je.FeedbackLaw(je.default_gains("feedback"))), ValueError,
     "FeedbackLaw does not read a 3-D stick-law input"),
    (lambda p: je.simulate(je.landing_trajectory_3d(*CASE), None, p,
                           mode=TwoSticks(je.default_gains_3d("feedback"))), ValueError,
     "four sticks.*got 2"),
])
def test_bad_3d_input_is_refused_before_compiling(params, call, err, match):
    with pytest.raises(err, match=match):
        call(params)



def test_gusts_and_noise_reach_the_3d_loop_as_documented(x64):
    """A 3-D feedback landing with gusts and sensor noise: its recorded thrusts and sticks,
    replayed through the independent plants (tests/_reference3d.py) with the gust sequence of
    the same key added as the wind in the helicopter's drag (model section 14: vertical gust
    w up, lateral gust v east, north gust 0; drag on the air-relative velocity), give its
    states; the spacecraft feels no gust; the noise reaches the law only (not the plant)."""
    p = je.mars_params()
    d = je.GustsAndNoise(1.5, 0.5, 0.4, 0.01, 0.002)
    g = _gains("feedback")
    key = jax.random.PRNGKey(4)
    tr = je.landing_trajectory_3d(*CASE)
    r = je.simulate(tr, g, p, mode="feedback", disturbance=d, key=key)
    calm = je.simulate(tr, g, p, mode="feedback")
    assert int(r.status) == 0
    n = r.t.shape[0] - 1
    # the gust sequence of the same key, from the disturbance component alone
    state, winds = d.init(key, p), []
    for k in range(n):
        state, sample = d.step(state, k, p)
        winds.append((float(sample.wind.w), float(sample.wind.v)))
    winds = np.array(winds)
    assert np.std(winds[:, 0]) > 0.1 and np.std(winds[:, 1]) > 0.1
    P = spec_params_3d("mars")
    thrust = np.stack([np.asarray(getattr(r, k)) for k in ("f1", "f2", "f3", "f4", "n_yaw")], 1)
    sticks = np.stack([np.asarray(getattr(r, k)) for k in STICKS], 1)
    xh = np.array([float(a[0]) for a in r.helicopter])
    drag = np.array([P["x_u"], P["y_v"], P["z_w"]])
    for k in range(n):
        wind = np.array([0.0, winds[k, 1], -winds[k, 0]])          # north, east, down
        f = lambda x, u, P: helicopter3d_rhs(x, u, P) - np.concatenate(
            [np.zeros(3), drag * wind, np.zeros(8)])
        xh = rk4(f, xh, sticks[k], P, 0.01)
        np.testing.assert_allclose(xh, [float(a[k + 1]) for a in r.helicopter], rtol=0,
                                   atol=1e-9, err_msg=f"step {k + 1}")
    xs, _ = replay_3d([float(a[0]) for a in r.spacecraft], xh, thrust, sticks, P)
    np.testing.assert_allclose(xs[:, 2], np.asarray(r.z_s), rtol=0, atol=1e-9)
    # the gusts moved the helicopter away from the calm flight, and through the law the
    # spacecraft's thrusts are its own (no gust on the spacecraft: same thrusts as calm)
    assert float(np.max(np.abs(np.asarray(r.y_h) - np.asarray(calm.y_h)))) > 0.01
    np.testing.assert_allclose(r.f1, calm.f1, rtol=1e-12, atol=1e-9)
