"""Adaptive emulation (jaxemu.emulation.adaptation): convergence of the parameter estimates to the
plant's constants, projection, freezing, adapt="none" unchanged, the composed loop's
margins, finite-difference gradients through the adaptive loop, drifting plants."""
import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from jaxemu.analysis import composed, stability
from jaxemu.emulation.adaptation import as_adapt_gains
from jaxemu.engine.metrics import Status
from jaxemu.plants.helicopter import HelicopterState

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


@functools.lru_cache(maxsize=None)
def _excited(n):
    """`_fly` of the aggressive rolled landing (-250 m, 0.4 rad, 16 s) on `_truth()` with the
    parameter estimator, n steps: flown (and compiled) once for the tests that read it."""
    return _fly(je.landing_trajectory(-250.0, 0.4, 16.0), _truth(), P, "parameters", n)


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
    s3, _ = _excited(300)
    assert float(jnp.max(jnp.abs(s3.emulator.adapt.R))) > 0


@pytest.mark.parametrize("options", [
    dict(mode="feedback", reference="spacecraft", inversion="coupled"),
    dict(mode="paper", inversion="linear"),
])
@pytest.mark.optimizing_compiler       # two programs to 5e-15 (conftest.py)
def test_an_estimator_without_authority_flies_the_rollout_of_adapt_none_bit_for_bit(options):
    """adapt="parameters" with a prior variance p0 = 1e-300 runs the whole estimator (filters,
    regressor, freezing rule, information, solve, projection) but its prior pins the estimates
    to exactly 1, so the inversion's model is the model: every signal of the rollout equals
    adapt="none"'s, bit for bit in "paper"; in "feedback" to the rounding of the model's
    constants computed from traced estimates (measured: 1.7e-15 of a signal's largest value
    on a 15 s landing, 0 on this one). Anything the adaptive path changes besides the model
    (a correction, the law's state, the sticks' record) shows here. Under the optimising
    compiler (conftest.py): unoptimised, the two differ by up to 1.1e-15."""
    traj = je.landing_trajectory(-120.0, 0.2, 10.0)
    g = G if options["mode"] == "feedback" else je.default_gains("paper")
    a = je.simulate(traj, g, _truth(), model=P, **options)
    b = je.simulate(traj, g, _truth(), model=P, adapt="parameters",
                    adapt_gains={"p0": 1e-300}, **options)
    for k in ("z_h", "phi_h", "y_h", "z_s", "phi_s", "delta_coll", "delta_roll", "f1", "f2"):
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        tol = 0.0 if options["mode"] == "paper" else 5e-15 * np.abs(x).max()
        np.testing.assert_allclose(y, x, rtol=0, atol=tol, err_msg=k)
    assert int(a.status) == int(b.status) == Status.OK
    # and the estimator does learn with a prior that lets it (the same flight, p0 default):
    # the model error is seen, the rollout differs
    c = je.simulate(traj, g, _truth(), model=P, adapt="parameters", **options)
    assert float(jnp.max(jnp.abs(c.z_h - a.z_h))) > 1e-3


@pytest.mark.optimizing_compiler       # arrays the optimising compiler wrote, to 1e-12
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
    traj = je.landing_trajectory(-150.0, 0.25, 10.0)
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


def test_a_pd_height_loop_with_an_observer_is_stable():
    """ki_coll = 0: the PID's integral state drives nothing (its eigenvalue 1 is no pole of
    the loop); the composed loop with a slow observer is stable, with the PD loop's margins."""
    g = G._replace(ki_coll=0.0)
    base = stability.loop_margins(g, "height", P)
    slow = composed.composed_margins(g, "height", P, options=dict(
        inversion="coupled", reference="spacecraft", adapt="disturbance",
        adapt_gains={"omega_h": 0.05}))
    assert base["stable"] and slow["stable"]
    assert abs(slow["phase_margin_deg"] - base["phase_margin_deg"]) < 1.0
    assert max(abs(p) for p in slow["closed_loop_poles"]) < 1


def _layer_vector(x_h, st):
    """The full state of the composed step as a flat vector: the helicopter's 8 states and
    every real leaf of the stick law's state, with the paths of the latter."""
    flat = jax.tree_util.tree_flatten_with_path(st)[0]
    real = [i for i, (_, a) in enumerate(flat) if jnp.issubdtype(jnp.asarray(a).dtype,
                                                                   jnp.inexact)]
    paths = list(HelicopterState._fields)
    for i in real:
        paths += [jax.tree_util.keystr(flat[i][0])] * int(np.size(flat[i][1]))
    v = np.concatenate([np.asarray(x_h, float)]
                       + [np.ravel(np.asarray(flat[i][1], float)) for i in real])
    return v, real, paths


def test_the_composed_loop_with_the_estimator_free_matches_finite_differences_of_the_step():
    """Linearised about an excited point (3 s into an aggressive rolled landing, the
    estimator learning: freezing rule open, R != 0, estimates moved off 1), with the estimator
    free (`composed.ESTIMATOR_FREE`), the project's loop (jacfwd of its composed step, some
    states held) against central differences, computed here, of the composed step built here
    from the public components on the FULL state (helicopter and every real leaf of the law's
    state): the held states neither feed the free ones nor the output (their columns are 0),
    so holding them is exact; A, B, C agree on the free states; L(z) agrees (measured 1.2e-6
    relative at 0.3-10 rad/s, with steps 1e-5 relative). With the estimator held as at a
    converged hover (the default), L(z) differs by up to 100 % at 0.3 rad/s: the check sees
    a wrong hold."""
    from jaxemu.control.controller import LoopPoint, TrajectoryController, closed_loop_field
    from jaxemu.emulation.layer import EmulationLayer, LayerInput
    from jaxemu.emulation.laws import FeedbackLaw
    from jaxemu.plants.helicopter import Sticks, helicopter_step
    from jaxemu.plants.spacecraft import SpacecraftState
    s, _ = _excited(300)
    st, x_h = s.emulator, s.helicopter
    assert float(jnp.max(jnp.abs(st.adapt.R))) > 0 and float(jnp.max(jnp.abs(st.adapt.r - 1))) > 1e-3
    h0, dt = float(x_h.h), 0.01
    opts = dict(inversion="coupled", reference="spacecraft", adapt="parameters")
    A, B, C = (np.asarray(m) for m in composed.composed_loop(
        G, "height", P, options=opts, h0=h0, point=(x_h, st), hold=composed.ESTIMATOR_FREE))

    # the composed step, here: the layer, the helicopter, the loop broken at the collective
    layer = EmulationLayer(FeedbackLaw(G), P, None, inversion="coupled",
                           reference="spacecraft", adapt="parameters", saturate=False, dt=dt)
    hover = je.landing_trajectory(-h0, 0.0, 10.0, zf=-h0)
    field = closed_loop_field(TrajectoryController(hover), (), P, dt)
    x_s = SpacecraftState(h0, 0.0, 0.0, 0.0, 0.0, 0.0)
    f = 0.5 * P.m_s * P.g_s
    trim = P.act_a0 * P.theta_hover / P.act_b0
    v0, real, paths = _layer_vector(x_h, st)
    leaves, tdef = jax.tree_util.tree_flatten(st)

    @jax.jit
    def step(v, u):
        xh = HelicopterState(*v[:8])
        out, o = list(leaves), 8
        for i in real:
            n = int(np.size(leaves[i]))
            out[i] = v[o:o + n].reshape(np.shape(leaves[i]))
            o += n
        s1, sticks = layer.step(jax.tree_util.tree_unflatten(tdef, out),
                                LayerInput(1.0, x_s, xh, f, f, field, LoopPoint(x_s, ())), P)
        xh1, _ = helicopter_step(xh, Sticks(trim + u, sticks.roll), P, dt=dt)
        return (jnp.concatenate([jnp.stack(list(xh1))] + [jnp.ravel(a) for a in (
            jax.tree_util.tree_leaves(s1)[i] for i in real)]), sticks.coll - trim)

    u0 = float(step(v0, 0.0)[1])                  # the stick the law commands there
    n = len(v0)
    Af, Cf = np.zeros((n, n)), np.zeros(n)
    for j in range(n):
        hj = 1e-5 * max(abs(v0[j]), 1e-3)
        e = np.zeros(n)
        e[j] = hj
        (xp, yp), (xm, ym) = step(v0 + e, u0), step(v0 - e, u0)
        Af[:, j] = (np.asarray(xp) - np.asarray(xm)) / (2 * hj)
        Cf[j] = (float(yp) - float(ym)) / (2 * hj)
    Bf = (np.asarray(step(v0, u0 + 1e-5)[0]) - np.asarray(step(v0, u0 - 1e-5)[0])) / 2e-5

    # the project's free states, by name: the helicopter less y, v_y; the law's leaves less
    # the held ones
    free = [i for i, pth in enumerate(paths) if pth not in ("y", "v_y") and not any(
        pth.endswith("." + h) for h in composed.ESTIMATOR_FREE)]
    held = sorted(set(range(n)) - set(free))
    assert len(free) == A.shape[0]
    assert np.all(Af[np.ix_(free, held)] == 0) and np.all(Cf[held] == 0)
    scale = np.abs(Af[np.ix_(free, free)]).max(0) + 1e-12
    np.testing.assert_allclose(A / scale, Af[np.ix_(free, free)] / scale, rtol=0, atol=1e-5)
    np.testing.assert_allclose(B[:, 0], Bf[free], rtol=0, atol=1e-8 * np.abs(Bf).max())
    np.testing.assert_allclose(C[0], Cf[free], rtol=0, atol=1e-7 * np.abs(Cf).max())
    w = np.array([0.3, 2.0, 10.0])
    z = np.exp(1j * w * dt)
    L_fd = np.array([-(Cf @ np.linalg.solve(zz * np.eye(n) - Af, Bf)) for zz in z])
    L = np.asarray(composed.composed_response(G, "height", P, w, options=opts, ss=(A, B, C)))
    np.testing.assert_allclose(L, L_fd, rtol=1.2e-5)
    # the estimator held (the hover's default) misses the loop through the estimates here
    held_ss = composed.composed_loop(G, "height", P, options=opts, h0=h0, point=(x_h, st))
    L_held = np.asarray(composed.composed_response(G, "height", P, w, options=opts,
                                                   ss=held_ss))
    assert np.max(np.abs(L_held / L_fd - 1)) > 0.1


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
    # one program gives the gradient and the loss values the central differences take
    vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
    _, grad = vg(*x)
    for i in range(2):
        h = 1e-5 * abs(x[i])
        up = list(x); up[i] += h
        dn = list(x); dn[i] -= h
        fd = (float(vg(*up)[0]) - float(vg(*dn)[0])) / (2 * h)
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


# ------------------------------------------------------------ trim="measured" (model 16.3)

_OFF_PLANTS = {"act_a0 -8 %": P.replace(act_a0=P.act_a0 * 0.92),
               "m_h -9 %": P.replace(m_h=P.m_h * 0.91),
               "c_atm +2.6 %": P.replace(c_atm=P.c_atm * 1.026)}


@pytest.mark.parametrize("name", sorted(_OFF_PLANTS))
def test_the_measured_trim_stick_holds_the_plants_level_hover(name):
    # closed form, section 3 written out: the actuator at rest under the stick sits at
    # theta = act_b0 delta / act_a0, and there the rotor thrust k_nl (c^3/3 theta - c^2/2)
    # carries m_h g_h
    from jaxemu.plants.helicopter import trim_stick
    p = _OFF_PLANTS[name]
    theta = p.act_b0 * float(trim_stick(p)) / p.act_a0
    thrust = p.k_nl * (p.c_atm**3 / 3 * theta - p.c_atm**2 / 2)
    assert thrust == pytest.approx(p.m_h * p.g_h, rel=1e-12)
    assert abs(float(trim_stick(p)) - float(trim_stick(P))) > 1e-3     # a real mismatch


@pytest.mark.parametrize("adapt", ["none", "disturbance"])
def test_a_measured_trim_removes_a_pure_trim_mismatch_exactly(adapt):
    # a helicopter 3 % heavier in g_h only needs a constant extra stick: its trim moves, its
    # stick effectiveness does not. Level landing (phi = 0 throughout): with the measured trim
    # the heave channel is exactly the nominal plant's (the offset, or the observer started
    # at the hover's acceleration, carries the extra weight from t_0); with the model's trim
    # the same plant is off by centimetres.
    traj = je.landing_trajectory(-100.0, 0.0, 10.0)
    heavy = P.replace(g_h=P.g_h * 1.03)
    fly = lambda plant, trim: je.simulate(traj, G, plant, model=P, adapt=adapt, trim=trim,
                                          **OPTS)
    nominal, measured, model = fly(P, "model"), fly(heavy, "measured"), fly(heavy, "model")
    gap = np.abs(np.asarray(measured.z_h) - np.asarray(nominal.z_h)).max()
    miss = np.abs(np.asarray(model.z_h) - np.asarray(nominal.z_h)).max()
    assert gap <= 1e-12 and miss > 0.01, (gap, miss)           # measured: gap 3e-14, miss 0.02-0.04
    from jaxemu.plants.helicopter import trim_stick
    offset = float(trim_stick(heavy) - trim_stick(P))
    np.testing.assert_allclose(np.asarray(measured.delta_coll) - np.asarray(nominal.delta_coll),
                               offset, rtol=1e-9)


@pytest.mark.parametrize("name", sorted(_OFF_PLANTS))
def test_the_parameter_estimator_started_on_the_measured_hover_flies_the_drawn_plants_better(
        name):
    # the Monte-Carlo tail's plants (docs/learned.md: act_a0 -8 %, m_h -9 %, c_atm +2.6 %), a
    # level landing, adapt="parameters": started on the hover's equation the estimator has the
    # trim from t_0 (measured: 0.36x, 0.32x, 0.35x the model's trim's max|e_z|). (A pure g_h
    # change is not: the estimator's parameters cannot hold it without moving the stick
    # effectiveness too, and there the start helps nothing.)
    traj = je.landing_trajectory(-100.0, 0.0, 10.0)
    err = {}
    for trim in ("model", "measured"):
        r = je.simulate(traj, G, _OFF_PLANTS[name], model=P, adapt="parameters", trim=trim,
                        **OPTS)
        err[trim] = np.abs(np.asarray(r.z_h) - np.asarray(r.z_s)).max()
    assert err["measured"] < 0.5 * err["model"], err


def test_a_measured_trim_on_the_nominal_plant_changes_nothing_without_adaptation():
    traj = je.landing_trajectory(-120.0, 0.3, 10.0)
    a = je.simulate(traj, G, P, trim="measured", **OPTS)
    b = je.simulate(traj, G, P, **OPTS)
    assert np.array_equal(np.asarray(a.z_h), np.asarray(b.z_h))
    assert np.array_equal(np.asarray(a.delta_coll), np.asarray(b.delta_coll))


@pytest.mark.parametrize("name", sorted(_OFF_PLANTS))
def test_the_parameter_estimator_starts_on_the_measured_hover(name):
    # the start estimates r0 satisfy the hover's equation g = psi0 . r (within the prior's
    # pull, Q / (w |psi0|^2) ~ 1e-4), so the adapted model's own trim stick (closed form:
    # act_a0 theta_hover(r) / act_b0(r), written out here) is the measured one
    from jaxemu.emulation.adaptation import adapt_init
    from jaxemu.plants.helicopter import trim_stick
    p = _OFF_PLANTS[name]
    x0 = HelicopterState(h=jnp.float64(100.0), v=0.0, phi=0.3, p=0.0, theta0=0.1, dtheta0=0.0,
                         y=0.0, v_y=0.0)
    g = je.DEFAULT_ADAPT
    r = np.asarray(adapt_init(x0, P, g, "parameters", trim_stick(p), 0.01).r)
    k_nl, b0 = P.k_nl * r[1], P.act_b0 * r[0] / r[1]
    th = (P.m_h * P.g_h / k_nl + P.c_atm**2 / 2) * 3 / P.c_atm**3
    stick = P.act_a0 * th / b0
    want, start = float(trim_stick(p)), float(trim_stick(P))
    assert abs(stick - want) <= 2e-4 * abs(start - want), (stick, want, start)
    assert r[2] == 1.0                                  # the hover says nothing of z_w
    # and without the measurement the estimator starts at its prior
    assert np.array_equal(np.asarray(adapt_init(x0, P, g, "parameters").r), np.ones(3))


def test_trim_is_a_checked_static_option_recorded_by_a_gains_file():
    o = je.Options.make(trim="measured", adapt="parameters")
    assert o.to_json() == {"adapt": "parameters", "trim": "measured"}
    assert je.Options.from_json(o.to_json()) == o
    with pytest.raises(ValueError, match="trim must be one of"):
        je.Options.make(trim="hover")
    with pytest.raises(ValueError, match="trim='measured' is not available in 3-D"):
        je.simulate(je.landing_trajectory_3d(-50.0, 0.1, 0.1, 10.0), je.default_gains_3d(),
                    P, mode="feedback", trim="measured")
