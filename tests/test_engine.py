"""The rollout engine: one scan over the composed step, pluggable observers and
disturbances, components as pytrees with static structure, and the flat API."""
import importlib
import inspect
import os
import pkgutil
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je


def test_save_every_is_the_full_rollout_subsampled(x64, params):
    tr = je.landing_trajectory(-60.0, 0.3, 3.0)
    g = je.default_gains("feedback")
    full = je.simulate(tr, g, params, mode="feedback")
    for k in (1, 7, 10):
        sub = je.simulate(tr, g, params, mode="feedback", observer=je.SaveEvery(k))
        n_states = -(-300 // k) + (1 if 300 % k == 0 else 0)
        assert sub.z_h.shape == (n_states,)
        np.testing.assert_array_equal(sub.t, full.t[::k][:n_states])
        np.testing.assert_allclose(sub.z_h, full.z_h[::k][:n_states], rtol=0, atol=1e-12)
        np.testing.assert_allclose(sub.delta_coll, full.delta_coll[::k], rtol=0, atol=1e-14)
        assert int(sub.status) == 0


def test_metrics_observer_memory_does_not_grow_with_the_horizon(params):
    """SaveMetrics keeps no per-step output: the compiled program's output and temporary
    buffers are the same size for 100 and 10000 steps."""
    g = je.default_gains("feedback")

    def size(n):
        f = jax.jit(lambda z0: je.simulate(je.landing_trajectory(z0, 0.1, n * 0.01), g, params,
                                           mode="feedback", n_steps=n, observer=je.SaveMetrics()))
        m = f.lower(-50.0).compile().memory_analysis()
        return m.output_size_in_bytes + m.temp_size_in_bytes

    assert size(10000) == size(100)


def test_a_hand_built_loop_runs_through_rollout(x64, params):
    """ClosedLoop from its components, run by `rollout`, equals simulate."""
    tr = je.landing_trajectory(-40.0, 0.2, 2.0)
    g = je.default_gains("feedback")
    desired = je.HeldTrajectory.for_steps(tr, 0.01)
    loop = je.ClosedLoop(je.TrajectoryController(desired),
                         je.EmulationLayer(je.FeedbackLaw(g), params, desired),
                         je.spacecraft_init(tr, params), jnp.round(tr.tf / 0.01), desired=desired)
    a = je.rollout(loop, params, 200)
    b = je.simulate(tr, g, params, mode="feedback")
    np.testing.assert_allclose(a.z_h, b.z_h, rtol=0, atol=1e-12)
    e = je.rollout(loop, params, 200, observer=je.SaveMetrics())
    assert float(e.max_ez) == pytest.approx(float(je.tracking_errors(b).max_ez), rel=1e-12)


def test_gusts_and_noise_are_driven_by_the_key_alone(params):
    tr = je.landing_trajectory(-40.0, 0.2, 2.0)
    g = je.default_gains("feedback")
    d = je.GustsAndNoise(std_w=1.0, std_v=1.0, noise_h=0.01)
    run = lambda k: je.streaming_errors(tr, g, params, mode="feedback", disturbance=d, key=k)
    a, b, c = run(jax.random.PRNGKey(0)), run(jax.random.PRNGKey(0)), run(jax.random.PRNGKey(1))
    assert float(a.max_ez) == float(b.max_ez) != float(c.max_ez)
    calm = je.streaming_errors(tr, g, params, mode="feedback")
    assert float(a.max_ez) > float(calm.max_ez)
    with pytest.raises(ValueError, match="pass key="):
        je.simulate(tr, g, params, disturbance=d)


def test_gust_statistics_are_stationary(x64):
    """The Gauss-Markov gust starts and stays at its stationary standard deviation, with
    correlation exp(-dt/tau) between steps (10^4 independent keys)."""
    d = je.GustsAndNoise(tau=2.0, std_w=0.3, std_v=0.1)
    keys = jax.random.split(jax.random.PRNGKey(3), 10000)

    def series(key):
        s0 = d.init(key, None)
        _, w = jax.lax.scan(lambda s, k: (lambda o: (o[0], o[1].wind.w))(d.step(s, k, None)),
                            s0, jnp.arange(50))
        return w
    w = np.asarray(jax.vmap(series)(keys))
    assert np.std(w[:, 0]) == pytest.approx(0.3, rel=0.03)
    assert np.std(w[:, -1]) == pytest.approx(0.3, rel=0.03)
    rho = np.corrcoef(w[:, 10], w[:, 11])[0, 1]
    assert rho == pytest.approx(np.exp(-0.01 / 2.0), abs=0.002)


def test_option_defaults_have_one_home():
    sig = inspect.signature(je.simulate)
    for k, v in je.OPTIONS.items():
        assert sig.parameters[k].default == v, k
    sig = inspect.signature(je.monte_carlo)
    for k, v in je.OPTIONS.items():
        assert sig.parameters[k].default == v, k


def test_no_function_shadows_a_submodule():
    for info in pkgutil.iter_modules(je.__path__):
        mod = importlib.import_module(f"jaxemu.{info.name}")
        if hasattr(je, info.name):
            assert getattr(je, info.name) is mod, info.name
    import jaxemu.engine.simulation
    assert isinstance(jaxemu.engine.simulation, types.ModuleType)


@pytest.mark.parametrize("kw, exc, match", [
    (dict(observer="all"), TypeError, "observer must be"),
    (dict(observer=je.SaveEvery(0)), ValueError, "SaveEvery.every"),
    (dict(disturbance=3), TypeError, "disturbance must be"),
    (dict(disturbance=je.GustsAndNoise(std_w=float("nan")), key=jax.random.PRNGKey(0)),
     ValueError, "disturbance.std_w must be finite"),
    (dict(dt=True), ValueError, "dt must be a positive"),
])
def test_bad_engine_arguments(params, kw, exc, match):
    with pytest.raises(exc, match=match):
        je.simulate(je.paper_trial(1), je.default_gains(), params, **kw)


def test_the_emulation_layer_checks_itself(params):
    layer = je.EmulationLayer(je.PaperLaw(je.default_gains()), params, None)
    with pytest.raises(ValueError, match='reference="desired" needs'):
        layer.check()
    with pytest.raises(TypeError, match="stick-law object"):
        je.EmulationLayer(object(), params, None, reference="spacecraft").check()
    with pytest.raises(ValueError, match="mode must be one of"):
        je.make_law("x", je.default_gains())


def _jaxemu_pytree_dataclasses():
    """Every dataclass jaxemu's modules define that is a registered pytree node, with an
    instance built without its constructor (each field set to 0.0; flattening reads only
    the fields)."""
    import dataclasses
    found = {}
    for info in pkgutil.walk_packages(je.__path__, "jaxemu."):
        if info.name.endswith("__main__"):
            continue
        mod = importlib.import_module(info.name)
        for obj in vars(mod).values():
            if (isinstance(obj, type) and dataclasses.is_dataclass(obj)
                    and obj.__module__ == mod.__name__):
                x = object.__new__(obj)
                for f in dataclasses.fields(obj):
                    object.__setattr__(x, f.name, 0.0)
                td = jax.tree_util.tree_structure(x)
                if td.num_leaves != 1 or td.num_nodes > 1:       # a node, not a leaf
                    found[obj] = td
    return found


def test_component_treedefs_tell_sibling_classes_apart():
    """Two classes with the same fields must have different treedefs: jit's caches key on
    them. `jax.tree_util.register_dataclass` (JAX 0.10.2) makes such treedefs compare equal
    while their hashes differ, and a `mode="literal"` rollout was seen to run the paper law's
    program (docs/engine.md); jaxemu registers through `register_pytree_dataclass`. Checked
    for every registered dataclass of the package, and for the laws by name."""
    from jaxemu.emulation.laws import FeedbackLaw, LiteralLaw, PaperLaw
    g = je.default_gains()
    tds = [jax.tree_util.tree_structure(L(g)) for L in (PaperLaw, LiteralLaw, FeedbackLaw)]
    assert tds[0] != tds[1] and tds[0] != tds[2] and tds[1] != tds[2]
    found = _jaxemu_pytree_dataclasses()
    assert PaperLaw in found and je.Params in found and je.Trajectory in found
    assert len(found) >= 30, len(found)
    classes = list(found)
    for i, a in enumerate(classes):
        for b in classes[i + 1:]:
            assert found[a] != found[b], (a, b)
    # each class against a stand-in with its fields registered by register_dataclass: equal
    # treedefs only for a class registered that way (also one with unique field names)
    from jaxemu.core.components import check_registration
    for c in classes:
        x = object.__new__(c)
        for f in __import__("dataclasses").fields(c):
            object.__setattr__(x, f.name, 0.0)
        check_registration(x, c.__name__)           # raises TypeError for such a class
    # and no source file registers that way (the probe in components.py aside)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    for d in ("jaxemu", "tuning", "benchmarks"):
        for dirpath, _, files in os.walk(os.path.join(root, d)):
            for f in files:
                if f.endswith(".py") and f != "components.py":
                    text = open(os.path.join(dirpath, f)).read()
                    assert "register_dataclass(" not in text and \
                        "tree_util.register_dataclass\n" not in text, f

    @je.component
    class One:
        x: float

    @je.register_pytree_dataclass
    @__import__("dataclasses").dataclass(frozen=True)
    class Other:
        x: float

    a, b = jax.tree_util.tree_structure(One(1.0)), jax.tree_util.tree_structure(Other(1.0))
    assert a != b and a == jax.tree_util.tree_structure(One(2.0))
    # the registration keeps register_dataclass's contract: paths, leaves, unflatten
    (path, leaf), = jax.tree_util.tree_flatten_with_path(One(3.0))[0]
    assert jax.tree_util.keystr(path) == ".x" and leaf == 3.0
    assert jax.tree_util.tree_map(lambda v: v + 1, Other(1.0)) == Other(2.0)



def test_a_users_class_registered_by_register_dataclass_is_refused(params):
    """A user's law or controller registered by `jax.tree_util.register_dataclass` (the JAX
    defect above) is refused before anything compiles, naming the fix; the same class
    registered by `jaxemu.register_pytree_dataclass` runs."""
    import dataclasses

    def law_class(register):
        @register
        @dataclasses.dataclass(frozen=True)
        class Hold:
            k: float

            def init(self, params, model):
                return ()

            def step(self, state, obs):
                return state, (obs.emu_coll * self.k, obs.emu_roll)
        return Hold

    bad = law_class(jax.tree_util.register_dataclass)
    with pytest.raises(TypeError, match="register_dataclass.*jaxemu.component"):
        je.simulate(je.paper_trial(1), je.default_gains(), params, mode=bad(1.0))
    with pytest.raises(TypeError, match="controller Hold is registered by"):
        je.simulate(je.paper_trial(1), je.default_gains(), params, controller=bad(1.0))
    good = law_class(je.register_pytree_dataclass)
    r = je.simulate(je.landing_trajectory(-20.0, 0.1, 0.5), je.default_gains(), params,
                    mode=good(1.0))
    assert int(r.status) == 0
