"""Adaptive emulation (jaxemu.emulation.adaptation): convergence of the parameter estimates to the
plant's constants, projection, freezing, adapt="none" unchanged, the composed loop's
margins, finite-difference gradients through the adaptive loop, drifting plants."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from jaxemu.analysis import composed, stability
from jaxemu.emulation.adaptation import as_adapt_gains
from jaxemu.engine.metrics import Status

from conftest import lapack_calls

pytestmark = pytest.mark.usefixtures("x64")

P = je.paper_params()
G = je.Gains(0.06, 0.035, 0.01, 1.0, 0.2, 0.5, 0.0, 0.0)      # margin-respecting gains
OPTS = dict(mode="feedback", reference="spacecraft", inversion="coupled")


def _fly(traj, plant, model, adapt, n, adapt_gains=None, disturbance=None, key=None):
    """Final loop state and the per-step estimates r and status of a rollout (scan over the
    engine's step)."""
    opts = je.Options.make(adapt=adapt, adapt_gains=adapt_gains, reference="spacecraft",
                           inversion="coupled")
    loop = je.landing_loop(traj, je.make_law("feedback", G), plant, opts, model=model,
                           disturbance=je.NoDisturbance() if disturbance is None
                           else disturbance)

    @jax.jit
    def run():
        s0 = loop.init(plant, key)

        def body(s, k):
            s1, rec = loop.step(s, k, plant)
            return s1, (s1.emulator.adapt.r, rec.sticks.estimate_bound)
        return jax.lax.scan(body, s0, jnp.arange(n))
    return run()


def _truth():
    """A plant 20 % / 7 % / 5 % off the emulator's model in z_w, k_nl, act_b0."""
    return P.replace(z_w=P.z_w * 1.2, k_nl=P.k_nl * 0.93, act_b0=P.act_b0 * 1.05)


def test_parameter_estimates_converge_to_the_plant_constants():
    # constant plant, an excited flight: an aggressive rolled landing (6|z0|/tf^2 = 5.9 m/s^2:
    # the regressors theta cos phi, cos phi and v do not stay collinear), still air
    plant = _truth()
    traj = je.landing_trajectory(-250.0, 0.4, 16.0)
    s, (r, _) = _fly(traj, plant, P, "parameters", 1600)
    # r = (k_nl act_b0 relative, k_nl relative, z_w relative): module docstring
    expect = np.array([0.93 * 1.05, 0.93, 1.2])
    # stated tolerance 2 % (measured 0.3 %, 1.5 %, 0.3 %: the model actuator starts at the
    # model's trim, not the plant's, which the emulator cannot measure)
    np.testing.assert_allclose(np.asarray(s.emulator.adapt.r), expect, rtol=0.02)
    # and it holds over the last 2 s of the flight
    np.testing.assert_allclose(np.asarray(r[1400:]), np.broadcast_to(expect, (200, 3)),
                               rtol=0.02)


def test_projection_holds_the_bounds_with_a_wrong_model_and_shows_in_the_status():
    plant = _truth()
    wrong = P.replace(z_w=P.z_w * 0.4, k_nl=P.k_nl * 1.3)     # the model far off
    traj = je.landing_trajectory(-200.0, 0.3, 20.0)
    ag = {"r_span": 0.1}
    _, (r, bound) = _fly(traj, plant, wrong, "parameters", 2000, adapt_gains=ag,
                         disturbance=je.GustsAndNoise(2.0, 0.3, 0.3),
                         key=jax.random.PRNGKey(0))
    r = np.asarray(r)
    assert r.min() >= 0.9 - 1e-12 and r.max() <= 1.1 + 1e-12
    assert np.any(np.asarray(bound))                  # held at a bound: it did want out
    res = je.simulate(traj, G, plant, model=wrong, adapt="parameters", adapt_gains=ag,
                      **OPTS)
    assert int(res.status) == Status.ESTIMATE_BOUND
    assert res.first_failure >= 0
    # a warning, not a failure: the rollout itself is sound
    assert not bool(res.diverged)


def test_freezing_engages_on_a_hover_without_excitation():
    hover = je.landing_trajectory(-100.0, 0.0, 10.0, zf=-100.0)
    s, (r, _) = _fly(hover, P, P, "parameters", 1000)
    a = s.emulator.adapt
    # a still hover: the regressor is constant, its variance 0: nothing is learnt
    np.testing.assert_array_equal(np.asarray(r), 1.0)
    np.testing.assert_array_equal(np.asarray(a.R), 0.0)
    assert float(a.ex[3]) <= 1e-12 * float(a.ex[:3] @ a.ex[:3])
    # while the same law learns in an excited flight (the rule opens)
    s3, _ = _fly(je.landing_trajectory(-250.0, 0.4, 16.0), _truth(), P, "parameters", 300)
    assert float(jnp.max(jnp.abs(s3.emulator.adapt.R))) > 0


@pytest.mark.parametrize("options", [
    dict(mode="feedback", reference="spacecraft", inversion="coupled"),
    dict(mode="paper", inversion="linear"),
])
def test_adapt_none_is_todays_rollout_bit_for_bit(options):
    traj = je.landing_trajectory(-120.0, 0.2, 15.0)
    g = G if options["mode"] == "feedback" else je.default_gains("paper")
    a = je.simulate(traj, g, P, **options)
    b = je.simulate(traj, g, P, adapt="none", adapt_gains={"omega_h": 3.0}, **options)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_the_golden_rollout_of_the_code_before_adaptation_is_reproduced():
    # tests/data/adapt_none_golden.npz was written by the commit before adaptation existed
    # (50c77cc) with tests/data/make_adapt_none_golden.py: a gusty feedback landing, float64
    import pathlib
    gold = np.load(pathlib.Path(__file__).parent / "data" / "adapt_none_golden.npz")
    traj = je.landing_trajectory(-150.0, 0.25, 18.0)
    res = je.simulate(traj, G, P.replace(z_w=P.z_w * 1.1), model=P,
                      disturbance=je.GustsAndNoise(2.0, 0.2, 0.2), key=jax.random.PRNGKey(7),
                      **OPTS)
    for k in gold.files:
        np.testing.assert_allclose(np.asarray(getattr(res, k)), gold[k], rtol=0, atol=1e-12,
                                   err_msg=k)
    assert int(res.status) == 0


@pytest.mark.parametrize("adapt", ["disturbance", "parameters"])
def test_adaptation_removes_most_of_the_model_error(adapt):
    traj = je.landing_trajectory(-150.0, 0.25, 20.0)
    plant = _truth()
    e0 = je.simulate(traj, G, plant, model=P, **OPTS)
    e1 = je.simulate(traj, G, plant, model=P, adapt=adapt, **OPTS)
    m0 = float(jnp.max(jnp.abs(e0.z_h - e0.z_s)))
    m1 = float(jnp.max(jnp.abs(e1.z_h - e1.z_s)))
    assert int(e1.status) == Status.OK
    assert m1 < 0.5 * m0, (m0, m1)


def test_composed_loop_without_adaptation_is_the_spec_loop():
    # independent reference: stability.loop_response builds L(z) from Eq. 8/9's transfer
    # functions with an exact ZOH; the composed step is linearised through RK4 (the rollout's
    # own discretisation), hence 1e-3 and not 1e-9
    w = np.array([0.3, 2.0, 10.0, 60.0])
    for loop in stability.LOOPS:
        a = np.asarray(stability.loop_response(G, loop, P, w))
        b = np.asarray(composed.composed_response(G, loop, P, w, options=dict(
            inversion="coupled", reference="spacecraft")))
        np.testing.assert_allclose(b, a, rtol=1e-3)


def test_a_slow_observer_leaves_the_margins_of_the_pid_loop():
    base = stability.loop_margins(G, "height", P)
    slow = composed.composed_margins(G, "height", P, options=dict(
        inversion="coupled", reference="spacecraft", adapt="disturbance",
        adapt_gains={"omega_h": 0.05}))
    fast = composed.composed_margins(G, "height", P, options=dict(
        inversion="coupled", reference="spacecraft", adapt="disturbance",
        adapt_gains={"omega_h": 10.0}))
    assert slow["stable"] and fast["stable"]
    assert abs(slow["phase_margin_deg"] - base["phase_margin_deg"]) < 1.0
    # a fast observer takes phase: the composed loop sees it
    assert fast["phase_margin_deg"] < base["phase_margin_deg"] - 5.0


def test_parameter_adaptation_at_hover_is_frozen_so_its_loop_is_the_pid_loop():
    # at a converged still hover the freezing rule holds the estimates: the linearised loop
    # is the PID's on the (adapted) model, its margins docs/model.md section 13's
    base = stability.loop_margins(G, "height", P)
    par = composed.composed_margins(G, "height", P, options=dict(
        inversion="coupled", reference="spacecraft", adapt="parameters"))
    for k in ("gain_margin_db", "phase_margin_deg", "ms"):
        assert par[k] == pytest.approx(base[k], rel=1e-3), k


@pytest.mark.parametrize("adapt, leaf", [("disturbance", "omega_h"), ("parameters", "omega_f")])
def test_gradient_through_the_adaptive_loop_matches_finite_differences(adapt, leaf):
    traj = je.landing_trajectory(-60.0, 0.2, 4.0)
    plant = _truth()
    gusts = je.GustsAndNoise(2.0, 0.3, 0.3)
    key = jax.random.PRNGKey(1)

    def loss(k_coll, a):
        g = G._replace(k_coll=k_coll)
        e = je.simulate(traj, g, plant, model=P, adapt=adapt, adapt_gains={leaf: a,
                        "r_min": 1e-12}, disturbance=gusts, key=key,
                        observer=je.SaveMetrics(), **OPTS)
        return e.mse_ez + 1e-4 * e.mse_ephi
    x = (0.06, float(getattr(as_adapt_gains(None), leaf)))
    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))(*x)
    for i in range(2):
        h = 1e-5 * abs(x[i])
        up = list(x); up[i] += h
        dn = list(x); dn[i] -= h
        fd = (float(loss(*up)) - float(loss(*dn))) / (2 * h)
        np.testing.assert_allclose(float(grad[i]), fd, rtol=1e-4)


def test_drift_changes_only_the_helicopter_and_follows_its_ramp():
    traj = je.landing_trajectory(-100.0, 0.0, 10.0)
    d = je.PlantDrift(je.NoDisturbance(), 0.05, 0.04, 10.0)
    st, s = d.step((), 500, P)
    c, k = s.plant_scale
    np.testing.assert_allclose([float(c), float(k)], [1.025, 0.98])
    # a drifting rollout equals the helicopter re-integrated outside the engine, step by
    # step, with the drifted constants and the recorded sticks
    res = je.simulate(traj, G, P, disturbance=d, **OPTS)
    x = res.helicopter
    from jaxemu.plants.helicopter import HelicopterState, Sticks, helicopter_step
    xs = xc = HelicopterState(*(np.asarray(v)[0] for v in x))
    step = jax.jit(lambda x, u, p: helicopter_step(x, u, p, dt=0.01)[0])
    for kk in range(300):
        sc = min(kk * 0.01 / 10.0, 1.0)
        pk = dataclasses.replace(P, c_atm=P.c_atm * (1 + 0.05 * sc),
                                 k_nl=P.k_nl * (1 - 0.04 * sc))
        u = Sticks(res.delta_coll[kk], res.delta_roll[kk])
        xs, xc = step(xs, u, pk), step(xc, u, P)
    np.testing.assert_allclose(float(xs.h), float(x.h[300]), rtol=0, atol=1e-10)
    # and the drift is seen: the same sticks through the constant plant end elsewhere
    assert abs(float(xc.h) - float(x.h[300])) > 1e-3


def test_a_batched_adaptive_rollout_compiles_without_lapack():
    """The estimator's 3x3 solve at every step of every scenario is `jaxemu.core.linsolve`'s, not a
    batched LAPACK kernel (those were seen to deadlock XLA's 2-thread CPU pool)."""
    traj = je.landing_trajectory(-100.0, 0.3, 10.0)
    f = jax.jit(jax.vmap(lambda s: je.simulate(traj, G, P.replace(z_w=P.z_w * s), n_steps=20,
                                               adapt="parameters", **OPTS).z_h))
    hlo = f.lower(jnp.ones(4)).as_text()
    assert not lapack_calls(hlo)


@pytest.mark.parametrize("adapt", ["disturbance", "parameters"])
def test_the_composed_margin_penalty_keeps_lapack_unbatched(adapt):
    """The adaptive loops' 22-state solves run one frequency at a time (lax.map): every LAPACK
    call of the penalty's gradient is unbatched (batched ones deadlocked the CPU pool)."""
    from jaxemu.analysis.requirements import MarginRequirements, margin_penalty
    req = MarginRequirements(6.0, 45.0, 2.0, 0.03)
    hlo = jax.jit(jax.grad(lambda g: margin_penalty(g, P, req, options={"adapt": adapt}))
                  ).lower(G).as_text()
    calls = lapack_calls(hlo)
    assert any("getrf" in ln for ln in calls)
    assert all('num_batch_dims = "0"' in ln for ln in calls), [c[:120] for c in calls]
