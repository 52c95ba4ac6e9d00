import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal

import jaxemu as je
from conftest import feasible_grid

# docs/model.md section 8: pure inversion, mode "paper", max height emulation error.
SPEC_MAX_EZ = {1: 3.9, 2: 2.7}


@pytest.mark.parametrize("trial", [1, 2])
def test_pure_inversion_reproduces_spec_figures(x64, params, trial):
    r = je.simulate(je.paper_trial(trial), je.default_gains("paper"), params)
    e = je.tracking_errors(r)
    assert float(e.max_ez) == pytest.approx(SPEC_MAX_EZ[trial], rel=0.10)
    assert not bool(r.diverged)
    n = 1000
    assert r.t.shape == (n + 1,) and r.f1.shape == (n,) and r.delta_coll.shape == (n,)
    assert float(r.t[-1]) == pytest.approx(10.0)
    assert float(r.z_s[0]) == float(r.z_h[0]) == -{1: 150.0, 2: 75.0}[trial]


@pytest.mark.parametrize("z0, tf", [(-150.0, 10.0), (-300.0, 20.0), (-30.0, 8.0), (-300.0, 8.0)])
def test_pure_inversion_tracks_desired_height_at_zero_roll(x64, params, z0, tf):
    """With phi = 0 and no saturation the height channel is exactly linear, so inverting Eq. 8
    leaves only the response to the start mismatch: the helicopter starts at theta_hover, at
    rest, while theta_ref(0) != theta_hover. That transient (actuator ~0.2 s, then heave
    1/0.68 s) settles to a constant offset. Bound: the error equals the linear system's free
    response from that mismatch (scipy lsim) to within (dt/2) max|dh_d/dt|, the height the
    half-step delay of zero-order-held reference sticks is worth (measured: 0.069 m of 0.11 m
    allowed for -150 m / 10 s, 0.21 of 0.28 m for -300 m / 8 s)."""
    tr = je.landing_trajectory(z0, 0.0, tf)
    dt = 0.01
    r = je.simulate(tr, je.default_gains("paper"), params, saturate=False, dt=dt)
    err = np.asarray(r.z_d - r.z_h)        # altitude error h_h - h_d
    th = lambda s: je.theta_reference(tr, s, params)
    th0, dth0 = jax.jvp(th, (0.0,), (1.0,))
    x0 = [float(params.theta_hover - th0), float(-dth0), 0.0, 0.0]   # (theta, theta', v, h) errors
    A = np.array([[0, 1, 0, 0], [-225, -21, 0, 0], [117, 0, -0.68, 0], [0, 0, 1, 0]], float)
    sys = scipy.signal.StateSpace(A, np.zeros((4, 1)), [[0, 0, 0, 1.0]], [[0.0]])
    t = np.asarray(r.t)
    _, free, _ = scipy.signal.lsim(sys, np.zeros_like(t), t, X0=x0)
    bound = dt / 2 * np.max(np.abs(np.asarray(tr.height(t).dh)))
    assert np.max(np.abs(err - free)) <= bound
    assert np.max(np.abs(err)) > 3 * bound     # the transient is real, not below the bound


def _loss(rollout):
    m = rollout.valid
    ez = jnp.where(m, rollout.z_h - rollout.z_s, 0.0)
    ephi = jnp.where(m, rollout.phi_h - rollout.phi_s, 0.0)
    return jnp.sum(ez**2 + (ephi / 0.01) ** 2) / jnp.sum(m)


GRAD_CASES = {
    "paper": je.Gains(0.9, 0.002, 0.2, 0.8, 0.003, 0.3, 0.001, 0.1),
    "feedback": je.Gains(0.08, 0.03, 0.04, 0.9, 0.15, 0.4, 0.002, 0.05),
}


@functools.partial(jax.jit, static_argnames="mode")
def _loss_and_grads(g, p, tr, mode):
    """(loss, (d/d gains, d/d params)) of a 300-step rollout along `tr`: one program per mode
    serves the gradient and every central difference of both tests below (the differences
    read its value)."""
    f = lambda g, p: _loss(je.simulate(tr, g, p, mode=mode, n_steps=300))
    return jax.value_and_grad(f, argnums=(0, 1))(g, p)


@pytest.mark.parametrize("mode", ["paper", "feedback"])
def test_gradient_wrt_gains_matches_central_differences(x64, params, mode):
    tr = je.landing_trajectory(-15.0, 0.3, 3.0)
    g0 = GRAD_CASES[mode]
    f = lambda g: _loss_and_grads(g, params, tr, mode)[0]
    assert not bool(je.simulate(tr, g0, params, mode=mode).saturated.any())
    grad = _loss_and_grads(g0, params, tr, mode)[1][0]
    for i, name in enumerate(je.Gains._fields):
        h = 1e-6 * max(abs(g0[i]), 1e-2)
        up, dn = g0._replace(**{name: g0[i] + h}), g0._replace(**{name: g0[i] - h})
        fd = (f(up) - f(dn)) / (2 * h)
        assert float(grad[i]) == pytest.approx(float(fd), rel=1e-4), name


@pytest.mark.parametrize("name", ["c_atm", "m_h", "k12", "m_s", "z_w", "arm"])
def test_gradient_wrt_params_matches_central_differences(x64, params, name):
    tr = je.landing_trajectory(-15.0, 0.3, 3.0)
    g = GRAD_CASES["feedback"]
    f = lambda p: _loss_and_grads(g, p, tr, "feedback")[0]
    grad = getattr(_loss_and_grads(g, params, tr, "feedback")[1][1], name)
    v = getattr(params, name)
    h = 1e-6 * abs(v)
    fd = (f(params.replace(**{name: v + h})) - f(params.replace(**{name: v - h}))) / (2 * h)
    # the central difference carries one ulp of the loss per 2h of roundoff: for `arm`, whose
    # effect cancels analytically in Eq. 5 (L = arm (F1 - F2) of thrusts mixed with the same
    # arm), the difference is that roundoff alone
    noise = 2 * np.finfo(float).eps * abs(float(f(params))) / (2 * h)
    assert float(grad) == pytest.approx(float(fd), rel=1e-4, abs=max(noise, 1e-12))


def test_jit_vmap_grad_composes(x64, params):
    tr = je.landing_trajectory(jnp.array([-60.0, -90.0, -120.0]), jnp.array([0.1, 0.2, 0.3]), 4.0)
    g = je.default_gains("feedback")
    per = lambda gains, traj: _loss(je.simulate(traj, gains, params, mode="feedback", n_steps=400))
    grads = jax.jit(jax.vmap(jax.grad(per), in_axes=(None, 0)))(g, tr)
    assert grads.k_coll.shape == (3,)
    single = jax.grad(per)(g, je.landing_trajectory(-90.0, 0.2, 4.0))
    np.testing.assert_allclose(grads.kd_roll[1], single.kd_roll, rtol=1e-9)
    assert all(np.all(np.isfinite(x)) for x in grads)


@pytest.mark.parametrize("mode", je.MODES)
def test_vmap_over_trajectories_equals_single_runs(x64, params, mode):
    z0 = np.linspace(-200.0, -40.0, 8)
    phi0 = np.linspace(-0.5, 0.5, 8)
    batch = je.simulate(je.landing_trajectory(z0, phi0, 10.0), je.default_gains(mode), params,
                        mode=mode)
    assert batch.z_h.shape == (8, 1001) and batch.diverged.shape == (8,)
    for i in range(8):
        one = je.simulate(je.landing_trajectory(z0[i], phi0[i], 10.0), je.default_gains(mode),
                          params, mode=mode)
        np.testing.assert_allclose(batch.z_h[i], one.z_h, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(batch.phi_h[i], one.phi_h, rtol=1e-10, atol=1e-12)


def test_vmap_over_params_for_monte_carlo(params):
    masses = jnp.array([13.5, 15.0, 16.5])
    batch = jax.tree_util.tree_map(lambda x: jnp.full((3,), x), params).replace(m_h=masses)
    run = jax.vmap(lambda p: je.tracking_errors(je.simulate(
        je.paper_trial(1), je.default_gains("paper"), p, model=params, n_steps=1000)).max_ez)
    e = run(batch)
    nominal = je.tracking_errors(je.simulate(je.paper_trial(1), je.default_gains("paper"), params))
    assert float(e[1]) == pytest.approx(float(nominal.max_ez), rel=1e-5)
    assert float(e[0]) != pytest.approx(float(e[2]), rel=1e-2)   # model error shows


@pytest.mark.parametrize("trial", [1, 2])
def test_float32_and_float64_agree(params, trial):
    g = je.default_gains("paper")
    r32 = je.simulate(je.paper_trial(trial), g, params)
    with jax.enable_x64(True):
        r64 = je.simulate(je.paper_trial(trial), g, params)
        assert r64.z_h.dtype == jnp.float64
    assert r32.z_h.dtype == jnp.float32
    for f in ("z_h", "z_s"):
        assert np.max(np.abs(np.asarray(getattr(r32, f), float) - np.asarray(getattr(r64, f)))) < 1e-2


def test_feedback_default_gains_meet_half_metre_on_the_grid(params):
    """default_gains("feedback"): max |e_z| <= 0.5 m on every feasible trajectory of the grid
    z0 in [-300, -30] m, phi0 in [-pi/5, pi/5], tf in [8, 20] s."""
    Z, P, T = feasible_grid(7, 5, 5)
    r = je.simulate(je.landing_trajectory(Z, P, T), je.default_gains("feedback"), params,
                    mode="feedback")
    e = je.tracking_errors(r)
    assert len(Z) > 100 and not bool(r.diverged.any())
    assert float(e.max_ez.max()) <= 0.5, float(e.max_ez.max())


def test_batch_of_different_durations_matches_single_runs(params):
    tf = np.array([10.0, 12.5, 20.0])          # 10 s: the one-trajectory program of trial 1
    batch = je.simulate(je.landing_trajectory(-100.0, 0.2, tf), je.default_gains("feedback"),
                        params, mode="feedback")
    assert batch.t.shape == (3, 2001)
    eb = je.tracking_errors(batch)
    for i, T in enumerate(tf):
        one = je.simulate(je.landing_trajectory(-100.0, 0.2, T), je.default_gains("feedback"),
                          params, mode="feedback")
        n = one.t.shape[0]
        assert int(batch.valid[i].sum()) == n
        np.testing.assert_allclose(batch.z_h[i, :n], one.z_h, rtol=1e-6, atol=1e-4)
        assert float(eb.max_ez[i]) == pytest.approx(float(je.tracking_errors(one).max_ez), rel=1e-4)


def test_custom_controller_replaces_eq6_and_is_clipped(params):
    def hover_thrust(t, x, p):
        return 0.5 * p.m_s * p.g_s + 0 * t, 0.5 * p.m_s * p.g_s + 1e6 * (t > 5.0)

    pm = params.replace(f_max=2000.0)
    r = je.simulate(je.landing_trajectory(-150.0, 0.0, 10.0), je.default_gains("feedback"), pm,
                    mode="feedback", controller=hover_thrust)
    assert float(jnp.max(r.f2)) == 2000.0 and float(r.f1[0]) == pytest.approx(1716.75)
    assert float(r.z_s[400]) == pytest.approx(-150.0, abs=1e-3)   # hovers until t = 5 s


def test_divergence_is_reported_not_hidden(params):
    bad = je.Gains(-50.0, 0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 0.0)
    r = je.simulate(je.paper_trial(1), bad, params, mode="feedback", saturate=False)
    assert bool(r.diverged)
    good = je.simulate(je.paper_trial(1), je.default_gains("feedback"), params, mode="feedback")
    assert not bool(good.diverged)


def test_checkpointed_rollout_equals_plain_with_same_gradient(x64, params):
    tr = je.landing_trajectory(-15.0, 0.3, 3.0)
    g = GRAD_CASES["feedback"]
    f = lambda g, c: _loss(je.simulate(tr, g, params, mode="feedback", checkpoint=c))
    vg = jax.jit(jax.value_and_grad(f), static_argnums=1)     # value and gradient, one program
    (fa, ga), (fb, gb) = vg(g, 70), vg(g, None)
    assert float(fa) == pytest.approx(float(fb), rel=1e-12)
    np.testing.assert_allclose(np.array(ga), np.array(gb), rtol=1e-9)


def test_coupled_inversion_beats_linear_on_trial_2(params):
    e = {inv: float(je.tracking_errors(je.simulate(je.paper_trial(2), je.default_gains("paper"),
                                                  params, inversion=inv)).max_ez)
         for inv in je.INVERSIONS}
    assert e["coupled"] < 0.7 * e["linear"]


@pytest.mark.parametrize("kw, exc, match", [
    (dict(mode="Paper"), ValueError, "mode must be one of"),
    (dict(inversion="quadratic"), ValueError, "inversion must be one of"),
    (dict(dt=0.0), ValueError, "dt must be a positive"),
    (dict(dt=float("nan")), ValueError, "dt must be a positive"),
    (dict(saturate="yes"), TypeError, "saturate"),
    (dict(controller=3), TypeError, "controller"),
    (dict(n_steps=0), ValueError, "n_steps"),
    (dict(checkpoint=-2), ValueError, "checkpoint"),
    (dict(model="paper"), TypeError, "model"),
])
def test_bad_options_raise_before_compiling(params, kw, exc, match):
    with pytest.raises(exc, match=match):
        je.simulate(je.paper_trial(1), je.default_gains(), params, **kw)


def test_bad_positional_arguments(params):
    with pytest.raises(TypeError, match="traj"):
        je.simulate((-150.0, 0.3, 10.0), je.default_gains(), params)
    with pytest.raises(TypeError, match="gains"):
        je.simulate(je.paper_trial(1), (1.0,) * 8, params)
    with pytest.raises(TypeError, match="params"):
        je.simulate(je.paper_trial(1), je.default_gains(), {"m_s": 350.0})
    with pytest.raises(ValueError, match="params.m_h"):
        je.simulate(je.paper_trial(1), je.default_gains(), je.Params(m_h=-1.0))
    with pytest.raises(ValueError, match="n_steps must be given"):
        jax.jit(lambda tr: je.simulate(tr, je.default_gains(), params).z_h)(je.paper_trial(1))


@pytest.mark.parametrize("mode", ["paper", "feedback"])
def test_spacecraft_reference_option_removes_the_guidance_deviation(params, mode):
    """Beyond SPEC: inverting the spacecraft's own motion (plus the coupled inversion) removes
    the error a feed-forward on the desired trajectory cannot see. Off by default."""
    tr = je.paper_trial(2)
    base = je.tracking_errors(je.simulate(tr, je.default_gains(mode), params, mode=mode))
    opt = je.tracking_errors(je.simulate(tr, je.default_gains(mode), params, mode=mode,
                                         inversion="coupled", reference="spacecraft"))
    assert float(opt.max_ez) < 0.3 * float(base.max_ez)
    assert float(opt.max_ephi) < 0.3 * float(base.max_ephi)


@pytest.mark.optimizing_compiler       # rtol 1e-12 between two programs (conftest.py)
@pytest.mark.parametrize("mode", ["paper", "feedback"])
def test_streaming_errors_equal_tracking_errors_and_differentiate(x64, params, mode):
    tr = je.landing_trajectory(np.array([-15.0, -25.0]), np.array([0.3, -0.2]), np.array([3.0, 2.5]))
    g = GRAD_CASES[mode]
    # each path's errors and the gradient of its loss from one program (value_and_grad with
    # the errors as aux): the stored rollout's tracking_errors, streaming_errors, and (one
    # mode: the segmented scan is the engine's, the same for every law) streaming_errors with
    # checkpoint=37
    full_e = lambda g: je.tracking_errors(je.simulate(tr, g, params, mode=mode))
    st_e = lambda g, c: je.streaming_errors(tr, g, params, mode=mode, checkpoint=c)
    with_aux = lambda e, v: (v, e)                  # one rollout per program, traced once
    vg_full = jax.jit(jax.value_and_grad(
        lambda g: (lambda e: with_aux(e, jnp.sum(e.rms_ez ** 2)))(full_e(g)), has_aux=True))
    vg_st = jax.jit(jax.value_and_grad(
        lambda g, c: (lambda e: with_aux(e, jnp.sum(e.mse_ez)))(st_e(g, c)), has_aux=True),
        static_argnums=1)
    (_, full), ga = vg_full(g)
    runs = [vg_st(g, None)] + ([vg_st(g, 37)] if mode == "feedback" else [])
    for (_, st), gb in runs:
        for k in full._fields:
            np.testing.assert_allclose(getattr(st, k), getattr(full, k), rtol=1e-12, err_msg=k)
        np.testing.assert_allclose(np.array(gb), np.array(ga), rtol=1e-9)
