"""The controller contract (docs/model.md sections 2 and 9): a stateful landing algorithm runs through
simulate, monte_carlo, the tuner and the reference="spacecraft" inversion, and agrees with
the same algorithm written out in a plain NumPy loop."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from _plant import collective_reference_of_motion
from benchmarks.peers import simulate_numpy


@je.component
class FilteredDescent:
    """A landing algorithm with state that changes every step: a first-order filter on the
    measured altitude and an integrator of the altitude error, descending at `rate` [m/s].
    tau [s], kp [1/s^2], kd [1/s], ki [1/s^3], att [1/s] attitude gain; dt [s] static."""
    tau: float = 0.05
    rate: float = 4.0
    kp: float = 1.5
    kd: float = 2.5
    ki: float = 0.3
    att: float = 4.0
    dt: float = je.static(0.01)

    def init(self, x_s0, params):
        z = 0.0 * x_s0.h
        return (x_s0.h, z, x_s0.h)           # filtered altitude, error integral, start altitude

    def step(self, state, t, x_s, params):
        hf, integ, h0 = state
        hf = hf + self.dt / (self.tau + self.dt) * (x_s.h - hf)
        e = (h0 - self.rate * t) - hf
        integ = integ + e * self.dt
        acc = self.kp * e + self.ki * integ + self.kd * (-self.rate - x_s.w)
        Z = params.m_s * (params.g_s + acc) / jnp.cos(x_s.phi)
        L = -params.ixx_s * self.att * (self.att / 4.0 * x_s.phi + x_s.p)
        return (hf, integ, h0), je.wrench_to_thrust(Z, L, params)


def numpy_filtered_descent(c: FilteredDescent, params, h0):
    """The same algorithm in NumPy, its state in the closure."""
    st = {"hf": np.array(h0, float), "i": np.zeros_like(np.asarray(h0, float)), "h0": h0}

    def ctrl(t, xs):
        h, w, phi, p = xs[0], xs[1], xs[2], xs[3]
        st["hf"] = st["hf"] + c.dt / (c.tau + c.dt) * (h - st["hf"])
        e = (st["h0"] - c.rate * t) - st["hf"]
        st["i"] = st["i"] + e * c.dt
        acc = c.kp * e + c.ki * st["i"] + c.kd * (-c.rate - w)
        Z = params.m_s * (params.g_s + acc) / np.cos(phi)
        L = -params.ixx_s * c.att * (c.att / 4.0 * phi + p)
        return (L + params.arm * Z) / (2 * params.arm), (params.arm * Z - L) / (2 * params.arm)
    return ctrl


@pytest.mark.parametrize("mode", ["feedback", "paper"])
def test_stateful_controller_equals_a_numpy_loop(x64, params, mode):
    z0, phi0 = np.array([-60.0, -35.0]), np.array([0.3, -0.2])
    c = FilteredDescent()
    g = je.default_gains(mode)._replace(d=0.002, d1=0.05)
    r = je.simulate(je.landing_trajectory(z0, phi0, 6.0), g, params, mode=mode, controller=c)
    peer = simulate_numpy(z0, phi0, 6.0, g, params, mode=mode, states=True,
                          controller=numpy_filtered_descent(c, params, -z0))
    np.testing.assert_allclose(-np.asarray(r.z_s).T, peer["h_s"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(-np.asarray(r.z_h).T, peer["h_h"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(r.phi_h).T, peer["phi_h"], rtol=0, atol=1e-11)
    # the algorithm really descends by its own law, not Eq. 6's cubic
    assert float(r.z_s[0, 300]) == pytest.approx(-60.0 + 4.0 * 3.0, abs=1.0)
    assert abs(float(r.z_s[0, 300] - r.z_d[0, 300])) > 5.0


def test_two_instances_share_one_compiled_program(params):
    from jaxemu.engine.simulation import _simulate_jit
    tr = je.landing_trajectory(-20.0, 0.1, 1.0)
    g = je.default_gains("feedback")
    run = lambda c: je.simulate(tr, g, params, mode="feedback", controller=c)
    run(FilteredDescent(tau=0.05))
    size = _simulate_jit._cache_size()
    a = run(FilteredDescent(tau=0.2, rate=2.0, kp=1.0))
    assert _simulate_jit._cache_size() == size             # new numbers: no new program
    b = run(FilteredDescent(tau=0.05))
    assert float(jnp.max(jnp.abs(a.z_s - b.z_s))) > 0.1    # the numbers did change the run
    run(FilteredDescent(dt=0.02))                          # new structure: a new program
    assert _simulate_jit._cache_size() == size + 1


def test_plain_function_controller_still_works_and_is_clipped(params):
    def hover_thrust(t, x, p):
        return 0.5 * p.m_s * p.g_s + 0 * t, 0.5 * p.m_s * p.g_s + 1e6 * (t > 5.0)
    pm = params.replace(f_max=2000.0)
    r = je.simulate(je.landing_trajectory(-150.0, 0.0, 10.0), je.default_gains("feedback"), pm,
                    mode="feedback", controller=hover_thrust)
    assert float(jnp.max(r.f2)) == 2000.0


def test_monte_carlo_runs_the_stateful_controller(x64):
    zero = je.ScenarioDist(z0=(-40.0, -15.0), tf=(3.0, 4.0), c_atm=0.0, m_h=0.0, z_w=0.0,
                           k12=0.0, k13=0.0, act_a0=0.0, gust_w=0.0, gust_v=0.0)
    g, p, c = je.default_gains("feedback"), je.paper_params(), FilteredDescent()
    r = je.monte_carlo(jax.random.PRNGKey(1), 4, g, dist=zero, controller=c)
    for i in range(4):
        tr = je.landing_trajectory(r.inputs["z0"][i], r.inputs["phi0"][i], r.inputs["tf"][i])
        e = je.tracking_errors(je.simulate(tr, g, p, mode="feedback", controller=c,
                                           n_steps=r.info["steps"]))
        assert r.metrics["max_ez"][i] == pytest.approx(float(e.max_ez), rel=1e-10)
        assert r.metrics["max_guidance"][i] == pytest.approx(float(e.max_guidance), rel=1e-10)


def test_tuning_step_with_the_stateful_controller(tmp_path):
    from tuning.batches import Ranges
    from tuning.loss import LossConfig, batch_loss
    from tuning.tune import TuneConfig, tune
    c = FilteredDescent()
    cfg = TuneConfig(mode="feedback", steps=2, batch=2, seed=1, checkpoint_every=5,
                     ranges=Ranges(z0=(-8.0, -4.0), phi0=(-0.3, 0.3), tf=(2.0, 2.0)))
    out = tune(cfg, str(tmp_path / "g.json"), progress=False, controller=c)
    assert len(out["loss_history"]) == 2 and np.isfinite(out["loss_history"]).all()
    # the loss is the controller's: Eq. 6 gives another one
    b = je.landing_trajectory(np.array([-20.0]), np.array([0.2]), np.array([2.0]))
    f = lambda ctrl: float(batch_loss(je.default_gains("feedback"), b, je.paper_params(),
                                      LossConfig(), mode="feedback", n_steps=200, options={},
                                      controller=ctrl)[0])
    assert f(c) != pytest.approx(f(None), rel=1e-3)


@pytest.mark.parametrize("t0", [0.3, 1.2])
def test_spacecraft_reference_moves_the_controller_state_at_its_own_rate(x64, params, t0):
    """reference="spacecraft" with a stateful controller: the controller's state enters the
    Lie derivatives as a continuous state moving at the rate of its own update,
    ds/dt = (step(s).state - s)/dt. The reference sticks equal the inversion of the motion of
    that continuous system (solve_ivp of (x, s), rtol 1e-13, then a polynomial fit)."""
    from scipy.integrate import solve_ivp
    c = FilteredDescent(tau=0.2)
    x = je.SpacecraftState(50.0, -3.0, 0.2, 0.05, 0.0, 0.0)
    state = (jnp.asarray(50.4), jnp.asarray(-0.3), jnp.asarray(55.0))
    field = je.closed_loop_field(c, state, params, dt=0.01)

    def rhs(t, v):
        z = je.LoopPoint(je.SpacecraftState(*v[:6]), tuple(jnp.asarray(u) for u in v[6:]))
        dz = field(z, t)
        return np.array([float(u) for u in (*dz.x, *dz.state)])

    v0 = np.array([float(u) for u in (*x, *state)])
    back, fwd = (solve_ivp(rhs, (t0, t0 + s * 0.1), v0, method="DOP853", rtol=1e-13, atol=1e-13,
                           dense_output=True) for s in (-1, 1))
    tau = np.linspace(t0 - 0.1, t0 + 0.1, 81)
    h = np.where(tau < t0, back.sol(np.minimum(tau, t0))[0], fwd.sol(np.maximum(tau, t0))[0])
    expect = collective_reference_of_motion(tau, h, t0, params)
    coll, _ = je.spacecraft_reference_sticks(x, t0, params, c, params, "linear", state=state,
                                             dt=0.01)
    assert float(coll) == pytest.approx(expect, rel=1e-6)
    held, _ = je.spacecraft_reference_sticks(x, t0, params, c, params, "linear", state=state)
    assert abs(float(held) - expect) > 1e-4          # holding the state is another convention


def test_spacecraft_reference_runs_with_the_stateful_controller(params):
    """The closed loop with it: after the start (the algorithm asks for a -10 m/s^2 step from
    rest, which the collective actuator cannot follow at once) the helicopter stays within
    5 cm; inverting the desired cubic instead, which this algorithm does not fly, misses by
    metres."""
    tr, g, c = je.landing_trajectory(-30.0, 0.2, 3.0), je.default_gains("feedback"), FilteredDescent()
    run = lambda ref: je.simulate(tr, g, params, mode="feedback", controller=c, reference=ref,
                                  inversion="coupled")
    r, d = run("spacecraft"), run("desired")
    assert int(r.status) == 0
    ez = np.abs(np.asarray(r.z_h - r.z_s))
    assert ez[100:].max() < 0.05 and ez.max() < 0.2 * float(je.tracking_errors(d).max_ez)


def test_gradient_through_the_stateful_controller(x64, params):
    """jit(vmap(grad)) of a loss through the loop with the stateful controller, against
    central differences of the gains and of a controller number."""
    c = FilteredDescent()
    tr = je.landing_trajectory(jnp.array([-20.0, -30.0]), jnp.array([0.2, -0.1]), 2.0)
    loss = lambda g, ctrl, t: je.streaming_errors(t, g, params, mode="feedback", controller=ctrl,
                                                  n_steps=200).mse_ez
    g0 = je.default_gains("feedback")
    grads = jax.jit(jax.vmap(jax.grad(loss, argnums=(0, 1)), in_axes=(None, None, 0)))(g0, c, tr)
    t1 = je.landing_trajectory(-30.0, -0.1, 2.0)
    for name in ("k_coll", "kd_coll"):
        h = 1e-6
        fd = (loss(g0._replace(**{name: getattr(g0, name) + h}), c, t1)
              - loss(g0._replace(**{name: getattr(g0, name) - h}), c, t1)) / (2 * h)
        assert float(getattr(grads[0], name)[1]) == pytest.approx(float(fd), rel=1e-5)
    h = 1e-6
    fd = (loss(g0, FilteredDescent(tau=0.05 + h), t1)
          - loss(g0, FilteredDescent(tau=0.05 - h), t1)) / (2 * h)
    assert float(grads[1].tau[1]) == pytest.approx(float(fd), rel=1e-5)


@pytest.mark.parametrize("bad, exc, match", [
    (3, TypeError, "controller must be a function"),
    (FilteredDescent(tau=float("nan")), ValueError, "controller.tau must be finite"),
])
def test_bad_controllers_raise_before_compiling(params, bad, exc, match):
    with pytest.raises(exc, match=match):
        je.simulate(je.paper_trial(1), je.default_gains(), params, controller=bad)


def test_an_object_that_is_not_a_pytree_is_refused(params):
    class Plain:
        def init(self, x, p):
            return ()

        def step(self, s, t, x, p):
            return s, (0.0, 0.0)
    with pytest.raises(TypeError, match="not a JAX pytree"):
        je.simulate(je.paper_trial(1), je.default_gains(), params, controller=Plain())
