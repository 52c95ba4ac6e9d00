"""The learned feed-forward (docs/model.md section 15, docs/learned.md): an untrained network
changes nothing bit for bit (simulate drops it; in the loop it adds exactly 0.0), the JSON form
round-trips exactly, bad networks are refused before anything compiles, gradients reach the
weights (checked against finite differences, under jit(vmap(grad)) too), a hand-set network
shifts the reference sticks by exactly out_scale times its output (checked against a NumPy
forward pass on features rebuilt in NumPy from the rollout), and the tuner trains it."""
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from conftest import hand_set_network
from jaxemu.emulation.learned import PLANAR_FEATURES, planar_scales
from jaxemu.engine import simulation

TRAJ = dict(z0=-10.0, phi0=0.3, tf=2.0)     # no stick saturates (smooth loss)


def _net(seed=1, width=6, depth=2, last=0.0):
    """A planar network; `last` > 0 sets its last layer to uniform(-last, last) draws."""
    return hand_set_network(2, seed, width, depth, last)


def _leaves_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


CASES = {
    "paper-desired": (je.landing_trajectory(**TRAJ), dict(mode="paper")),
    "feedback-spacecraft": (je.landing_trajectory(**TRAJ),
                            dict(mode="feedback", reference="spacecraft", inversion="coupled")),
    "literal-desired-adapt": (je.landing_trajectory(**TRAJ),
                              dict(mode="literal", adapt="parameters")),
    "divert-position": (je.DivertLanding(z0=-10.0, tf=4.0, y1=1.0, t_div=0.0, phi0=0.1),
                        dict(mode="feedback", reference="spacecraft", inversion="coupled",
                             track="position")),
}


@pytest.mark.parametrize("case", list(CASES))
def test_an_untrained_network_reproduces_the_rollout_bit_for_bit(x64, case):
    traj, kw = CASES[case]
    g, p = je.default_gains(kw["mode"]), je.paper_params()
    plain = je.simulate(traj, g, p, **kw)
    learned = je.simulate(traj, g, p, learned=_net(), **kw)
    _leaves_equal(plain, learned)


def test_in_the_loop_an_untrained_network_adds_exactly_zero(x64):
    """Without `simulate`'s dropping of an untrained network (`elide_untrained`): the same
    rollout up to XLA's FMA contraction, which follows the compiled program's fusions."""
    from jaxemu.emulation.learned import elide_untrained
    net = _net()
    assert elide_untrained(net) is None and elide_untrained(_net(last=0.1)) is not None
    p, traj = je.paper_params(), je.landing_trajectory(**TRAJ)
    law = je.make_law("feedback", je.default_gains("feedback"))
    opts = je.Options.make(reference="spacecraft", inversion="coupled", adapt="disturbance")
    fly = jax.jit(lambda n: je.rollout(je.landing_loop(traj, law, p, opts, learned=n), p, 200))
    plain, learned = fly(None), fly(net)
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(learned)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-13)


def test_the_json_form_round_trips_exactly_and_through_a_gains_file(x64, tmp_path):
    from jaxemu.io.gainsfile import load_gains_file, write_gains_file
    net = _net(last=0.3)
    d = json.loads(json.dumps(net.to_json()))
    back = je.LearnedFeedforward.from_json(d)
    _leaves_equal(net, back)
    assert back.to_json() == net.to_json()
    assert (back.in_scale, back.out_scale, back.activation, back.features, back.sizes) == \
        (net.in_scale, net.out_scale, net.activation, net.features, (17, 6, 6, 2))
    path = str(tmp_path / "g.json")
    g = je.default_gains("paper")
    write_gains_file(path, "paper", g, {"learned": net})
    gf = load_gains_file(path)
    assert gf["options"]["learned"] == net.to_json()
    traj = je.landing_trajectory(**TRAJ)
    a = je.simulate(traj, gf["gains"], je.paper_params(), mode=gf["mode"], **gf["options"])
    b = je.simulate(traj, g, je.paper_params(), learned=net)
    _leaves_equal(a, b)


def _bad(mutate):
    d = _net().to_json()
    mutate(d)
    return d


def _set(path, value):
    def f(d):
        *head, last = path
        for k in head:
            d = d[k]
        d[last] = value
    return f


BAD = [
    (_set(("weights", 1), np.zeros((6, 5)).tolist()), r"weights\[1\] has shape \(6, 5\), "
                                                      r"expected \(6, 6\)"),
    (_set(("weights", 0, 2, 3), float("nan")), r"weights\[0\] must be finite"),
    (_set(("biases", 2, 1), float("inf")), r"biases\[2\] must be finite"),
    (_set(("activation",), "sigmoidal"), "unknown activation 'sigmoidal'"),
    (_set(("features",), "3d"), r"a network for the 3-D layer \('3d' features"),
    (_set(("features",), "spherical"), r"a network for an unknown layer \('spherical'"),
    (_set(("in_scale", 0), -1.0), "in_scale must be a non-empty list of finite numbers > 0"),
    (_set(("kind",), "rnn"), "kind must be 'mlp'"),
    (lambda d: d.pop("biases"), r"missing \['biases'\]"),
    (lambda d: d.update(extra=1), r"unknown \['extra'\]"),
    (lambda d: d.update(sizes=[16, 6, 6, 2], in_scale=d["in_scale"][:16],
                        weights=[np.zeros((6, 16)).tolist()] + d["weights"][1:]),
     "a network for 16 features is given to a layer with 17 features"),
    (lambda d: d.update(sizes=[17, 6, 6, 3], out_scale=d["out_scale"] + [0.1],
                        weights=d["weights"][:2] + [np.zeros((3, 6)).tolist()],
                        biases=d["biases"][:2] + [[0.0, 0.0, 0.0]]),
     "a network for 3 channels is given to a layer with 2 channels"),
]


@pytest.mark.parametrize("mutate, match", BAD)
def test_bad_networks_are_refused_before_compiling(mutate, match):
    d = _bad(mutate)
    before = simulation._simulate_jit._cache_size()
    with pytest.raises(ValueError, match=match):
        je.simulate(je.landing_trajectory(**TRAJ), je.default_gains(), je.paper_params(),
                    learned=d)
    assert simulation._simulate_jit._cache_size() == before


def test_bad_network_objects_and_files_are_refused(tmp_path):
    from jaxemu.io.gainsfile import GainsFileError, load_gains_file
    net = _net()
    nan = eqx.tree_at(lambda n: n.layers[0].bias, net, net.layers[0].bias.at[1].set(jnp.nan))
    traj, g, p = je.landing_trajectory(**TRAJ), je.default_gains(), je.paper_params()
    with pytest.raises(ValueError, match=r"learned\.layers.*must be finite"):
        je.simulate(traj, g, p, learned=nan)
    with pytest.raises(ValueError, match="activation"):
        je.simulate(traj, g, p, learned=je.LearnedFeedforward(
            net.layers, net.in_scale, net.out_scale, "swish", "planar"))
    with pytest.raises(TypeError, match="LearnedFeedforward or its JSON object"):
        je.simulate(traj, g, p, learned=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"learned: a network for 16 features"):
        je.monte_carlo(jax.random.PRNGKey(0), 2, je.default_gains("feedback"),
                       learned=_bad(next(m for m, pat in BAD if "16 features" in pat)))
    with pytest.raises(ValueError, match="width must be an integer >= 1"):
        je.LearnedFeedforward.planar(width=0)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"mode": "paper", "gains": dict(zip(je.Gains._fields, g)),
                                "options": {"learned": _bad(next(m for m, pat in BAD if "activation" in pat))}}))
    with pytest.raises(GainsFileError, match="unknown activation"):
        load_gains_file(str(path))


def _loss(net, traj, mode="feedback"):
    e = je.streaming_errors(traj, je.default_gains(mode), je.paper_params(), mode=mode,
                            learned=net, n_steps=200)
    return e.mse_ez + e.mse_ephi


def test_the_gradient_reaches_the_weights_as_finite_differences_say(x64):
    net, traj = _net(last=0.05), je.landing_trajectory(**TRAJ)
    grad = jax.grad(_loss)(net, traj)
    # central differences, h = 1e-6 on O(0.1..1) weights; the loss is smooth there (no stick
    # saturates): agreement to 1e-5 relative, the FD truncation and rounding error ~1e-8
    for get, idx in ((lambda n: n.layers[0].weight, (2, 3)), (lambda n: n.layers[1].bias, (4,)),
                     (lambda n: n.layers[2].weight, (0, 1)), (lambda n: n.layers[2].bias, (1,))):
        h = 1e-6
        moved = lambda s: eqx.tree_at(get, net, get(net).at[idx].add(s))
        fd = (_loss(moved(h), traj) - _loss(moved(-h), traj)) / (2 * h)
        g = get(grad)[idx]
        assert abs(float(g)) > 1e-8
        assert float(g) == pytest.approx(float(fd), rel=1e-5, abs=1e-12)


def test_jit_vmap_grad_over_a_batch_without_recompiling(x64):
    trajs = je.landing_trajectory(np.array([-10.0, -8.0, -12.0]), np.array([0.3, -0.2, 0.0]),
                                  np.array([2.0, 2.0, 2.5]))
    f = jax.jit(jax.vmap(jax.grad(_loss), in_axes=(None, 0)))
    net = _net(last=0.05)
    grads = f(net, trajs)
    one = jax.grad(_loss)(net, jax.tree_util.tree_map(lambda a: a[1], trajs))
    for a, b in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(one)):
        assert a.shape[0] == 3
        np.testing.assert_allclose(np.asarray(a[1]), np.asarray(b), rtol=1e-9, atol=1e-14)
    f(_net(seed=2, last=0.1), trajs)        # new weights: the same program
    assert f._cache_size() == 1


def _numpy_features(r, traj, p):
    """The planar features of every input step, rebuilt in NumPy from the rollout (plain
    run's references; Eq. 10's integrals by their exact update; the cubic and the line)."""
    n = r.f1.shape[0]
    t = np.asarray(r.t[:n], float)
    sc = {k: np.asarray(getattr(r.spacecraft, k), float)[:n] for k in
          ("h", "w", "phi", "p", "y", "v_y")}
    u, dt = np.asarray(r.f1 - r.f2, float), 0.01
    i1, i2 = np.zeros(n), np.zeros(n)
    for k in range(1, n):
        i2[k] = i2[k - 1] + i1[k - 1] * dt + u[k - 1] * dt**2 / 2
        i1[k] = i1[k - 1] + u[k - 1] * dt
    z0, tf, phi0 = TRAJ["z0"], TRAJ["tf"], TRAJ["phi0"]
    a2, a3 = 3 * (0 - z0) / tf**2, -2 * (0 - z0) / tf**3
    h_d, dh_d = -(z0 + a2 * t**2 + a3 * t**3), -(2 * a2 * t + 3 * a3 * t**2)
    phi_d, dphi_d = phi0 - phi0 / tf * t, np.full(n, -phi0 / tf)
    cols = dict(t=t, **{f"{k}_s": v for k, v in sc.items()}, f1=np.asarray(r.f1, float),
                f2=np.asarray(r.f2, float), coll_ref=np.asarray(r.delta_collref, float),
                roll_ref=np.asarray(r.delta_rollref, float), i1=i1, i2=i2, h_d=h_d,
                dh_d=dh_d, phi_d=phi_d, dphi_d=dphi_d)
    return np.stack([cols[k] for k in PLANAR_FEATURES], axis=-1)


def test_a_hand_set_network_shifts_the_reference_sticks_by_its_output(x64):
    p, traj = je.paper_params(), je.landing_trajectory(**TRAJ)
    net = _net(last=0.2)
    plain = je.simulate(traj, je.default_gains(), p)
    r = je.simulate(traj, je.default_gains(), p, learned=net)
    np.testing.assert_array_equal(np.asarray(r.spacecraft.h), np.asarray(plain.spacecraft.h))
    x = _numpy_features(plain, traj, p) / np.asarray(planar_scales(p)[0])
    for k, d in enumerate(net.layers):
        w, b = np.asarray(d.weight, float), np.asarray(d.bias, float)
        x = x @ w.T + b
        x = np.tanh(x) if k < len(net.layers) - 1 else x
    shift = x * np.asarray(net.out_scale)
    assert np.max(np.abs(shift)) > 1e-3
    for i, name in enumerate(("delta_collref", "delta_rollref")):
        got = np.asarray(getattr(r, name), float) - np.asarray(getattr(plain, name), float)
        np.testing.assert_allclose(got, shift[:, i], rtol=1e-11, atol=1e-15)
    assert np.max(np.abs(np.asarray(r.z_h - plain.z_h))) > 1e-4    # the helicopter did move


def test_the_reports_parts_are_the_networks_output_and_the_laws_own(x64, tmp_path):
    """`tuning.report.learned_parts` (the report's `_learned.png`) on a hand-set network: its
    learned correction is the NumPy forward pass on the NumPy-rebuilt features (as above), the
    law's part is the applied sticks minus the reference the law got, and the run without the
    network is the plain rollout; the figure is written."""
    from tuning import report
    from tuning.config import TuneConfig
    p, traj = je.paper_params(), je.landing_trajectory(**TRAJ)
    net, g = _net(last=0.2), je.default_gains("feedback")
    cfg = TuneConfig(mode="feedback", steps=1, learned="mlp")
    parts = report.learned_parts(cfg, g, dict(TRAJ), p, options={"learned": net})
    plain = je.simulate(traj, g, p, mode="feedback")
    r = je.simulate(traj, g, p, mode="feedback", learned=net)
    x = _numpy_features(plain, traj, p) / np.asarray(planar_scales(p)[0])
    for k, d in enumerate(net.layers):
        x = x @ np.asarray(d.weight, float).T + np.asarray(d.bias, float)
        x = np.tanh(x) if k < len(net.layers) - 1 else x
    shift = x * np.asarray(net.out_scale)
    for i, key in enumerate(("coll", "roll")):
        np.testing.assert_allclose(parts[key]["learned"], shift[:, i], rtol=1e-11, atol=1e-15)
        np.testing.assert_array_equal(parts[key]["ref"], np.asarray(getattr(plain,
                                                                            f"delta_{key}ref")))
        np.testing.assert_array_equal(parts[key]["law"],
                                      np.asarray(getattr(r, f"delta_{key}"), float)
                                      - np.asarray(getattr(r, f"delta_{key}ref"), float))
    np.testing.assert_array_equal(parts["e_z_without"], np.asarray(plain.z_h - plain.z_s))
    assert np.max(np.abs(parts["e_z"] - parts["e_z_without"])) > 1e-4
    path = report.plot_learned_parts(cfg, g, dict(TRAJ), str(tmp_path / "l.png"), p,
                                     options={"learned": net})
    assert (tmp_path / "l.png").stat().st_size > 20_000 and path.endswith("l.png")


def test_the_correction_reads_nothing_of_the_helicopter(x64):
    p, traj = je.paper_params(), je.landing_trajectory(**TRAJ)
    law = je.make_law("feedback", je.default_gains("feedback"))
    net = _net(last=0.2)

    def fly(dh0, learned):
        loop = je.landing_loop(traj, law, p, je.Options.make(), dh0=dh0, learned=learned)
        r = je.rollout(loop, p, 200)
        return np.asarray(r.delta_collref), np.asarray(r.delta_rollref)
    shifted = [np.subtract(fly(dh, net), fly(dh, None)) for dh in (0.0, 0.7)]
    np.testing.assert_array_equal(*shifted)


def test_monte_carlo_takes_the_network_and_its_json(x64):
    dist = je.ScenarioDist(tf=(2.0, 2.5), z0=(-10.0, -5.0))
    key, g = jax.random.PRNGKey(4), je.default_gains("feedback")
    plain = je.monte_carlo(key, 4, g, dist=dist, chunk=4, warmup=False)
    res = je.monte_carlo(key, 4, g, dist=dist, chunk=4, warmup=False,
                         learned=_net().to_json())
    for k in plain.metrics:
        np.testing.assert_array_equal(plain.metrics[k], res.metrics[k])
    assert res.info["learned"].startswith("mlp 17-6-6-2 tanh")
    moved = je.monte_carlo(key, 4, g, dist=dist, chunk=4, warmup=False,
                           learned=_net(last=0.2))
    assert not np.array_equal(moved.metrics["max_ez"], plain.metrics["max_ez"])


def test_the_command_lines_pick_the_network_up_from_a_gains_file(tmp_path, capsys):
    from jaxemu.cli import margins, montecarlo
    from jaxemu.io.gainsfile import write_gains_file
    path = str(tmp_path / "g.json")
    net = _net(last=0.1)
    write_gains_file(path, "feedback", je.default_gains("feedback"), {"learned": net})
    a = montecarlo.parser().parse_args(["--n", "2", "--gains", path, "--adapt", "none"])
    assert montecarlo._inputs(a)["opts"]["learned"] == net.to_json()
    assert margins.main([path]) == 0
    out = capsys.readouterr().out
    assert "the loops above are the PID's; the network is a feed-forward outside them" in out
    plain = str(tmp_path / "plain.json")
    write_gains_file(plain, "feedback", je.default_gains("feedback"), {})
    assert margins.main([plain]) == 0
    table = lambda s: [ln for ln in s.splitlines() if ln.strip().startswith(("height", "roll"))]
    assert table(capsys.readouterr().out) == table(out)


def test_evaluate_flies_the_files_network(tmp_path, capsys):
    from jaxemu.io.gainsfile import write_gains_file
    from tuning import evaluate
    path, cases, out = (str(tmp_path / n) for n in ("g.json", "cases.csv", "out.json"))
    net = _net(last=0.1)
    write_gains_file(path, "paper", je.default_gains("paper"), {"learned": net})
    (tmp_path / "cases.csv").write_text("z0,phi0,tf\n-8.0,0.2,2.0\n")
    assert evaluate.main([path, "--cases", cases, "--json", out]) == 0
    assert "mlp 17-6-6-2 tanh" in capsys.readouterr().out
    got = json.loads((tmp_path / "out.json").read_text())["cases"][0]["max_ez"]
    e = je.tracking_errors(je.simulate(je.landing_trajectory(-8.0, 0.2, 2.0),
                                       je.default_gains("paper"), je.paper_params(),
                                       learned=net))
    plain = je.tracking_errors(je.simulate(je.landing_trajectory(-8.0, 0.2, 2.0),
                                           je.default_gains("paper"), je.paper_params()))
    assert got == pytest.approx(float(e.max_ez), rel=1e-5)
    assert abs(float(e.max_ez) - float(plain.max_ez)) > 1e-3 * float(plain.max_ez)


def test_the_tuner_trains_the_network_with_the_gains_and_resumes_bit_for_bit(x64, tmp_path):
    from tuning.config import TuneConfig
    from tuning.loop import tune
    cfg = TuneConfig(mode="feedback", steps=4, batch=3, checkpoint_every=2, lr=0.01,
                     ranges=je.Ranges(z0=(-8.0, -4.0), phi0=(-0.3, 0.3), tf=(2.0, 2.5)),
                     options={"reference": "spacecraft", "inversion": "coupled"},
                     learned="mlp", learned_width=4, learned_depth=1, learned_lr=1e-3,
                     scales="fixed")
    whole = tune(cfg, str(tmp_path / "whole.json"), progress=False)
    part = str(tmp_path / "part.json")
    tune(cfg, part, progress=False, stop_after=2)
    resumed = tune(cfg, part, progress=False, resume=True)
    for k in ("gains", "options", "loss_history"):
        assert resumed[k] == whole[k], k
    net = je.LearnedFeedforward.from_json(whole["options"]["learned"])
    assert net.sizes == (17, 4, 2)
    assert np.any(np.asarray(net.layers[-1].weight) != 0)          # the network was trained
    assert whole["gains"] != dict(zip(je.Gains._fields, je.default_gains("feedback")))
    assert whole["loss_history"][-1] < whole["loss_history"][0]
    frozen = tune(TuneConfig(**{**cfg.__dict__, "freeze_gains": True}),
                  str(tmp_path / "frozen.json"), progress=False)
    start = dict(zip(je.Gains._fields, je.default_gains("feedback")))
    assert frozen["gains"] == pytest.approx(start, rel=1e-15)     # gains / scale * scale
    last = je.LearnedFeedforward.from_json(frozen["options"]["learned"]).layers[-1].weight
    assert np.any(np.asarray(last) != 0) and frozen["options"] != whole["options"]
    with pytest.raises(ValueError, match="--freeze-gains .* needs --learned mlp"):
        TuneConfig(mode="feedback", freeze_gains=True)


def test_untrained_zeroes_the_last_layer_alone_and_is_elided():
    """`untrained(net)` (the tuner report's start network): the last layer's weights and bias
    exactly zero, every other leaf and the structure `net`'s, so `simulate` drops it as it
    drops a fresh network."""
    from jaxemu.emulation.learned import elide_untrained, untrained
    net = _net(last=0.3)
    z = untrained(net)
    assert jax.tree_util.tree_structure(z) == jax.tree_util.tree_structure(net)
    assert not np.any(np.asarray(z.layers[-1].weight)) and not np.any(np.asarray(z.layers[-1].bias))
    for a, b in zip(jax.tree_util.tree_leaves(z.layers[:-1]),
                    jax.tree_util.tree_leaves(net.layers[:-1])):
        np.testing.assert_array_equal(a, b)
    assert elide_untrained(net) is net and elide_untrained(z) is None
