"""The learned feed-forward in 3-D (docs/model.md sections 14 and 15, docs/learned.md,
`jaxemu.emulation.learned3d`): a hand-set network shifts the four reference sticks by exactly
out_scale times its output (a NumPy forward pass on the 34 features rebuilt in NumPy from the
rollout), an untrained one adds exactly zero in the loop (two attitude-track landings; a
divert with position tracking flies a trained one in test_tuning3d.py's divert fixture),
gradients reach the weights (central differences), Monte-Carlo flies it as `simulate` does,
and a network of the other dimension's layer is refused before compiling, in `simulate` and in
a gains file (in `monte_carlo`: test_montecarlo3d.py), while the Monte-Carlo command line
takes a 3-D file that holds one."""
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from conftest import hand_set_network
from jaxemu.emulation.learned3d import SPATIAL_FEATURES, spatial_scales

TRAJ = dict(z0=-10.0, phi0=0.3, pitch0=-0.25, tf=2.0)     # no stick saturates
FB = dict(mode="feedback", reference="spacecraft", inversion="coupled")


def _net(seed=1, width=6, depth=2, last=0.0):
    """A 3-D network; `last` > 0 sets its last layer to uniform(-last, last) draws."""
    return hand_set_network(3, seed, width, depth, last)


def test_the_3d_layers_network_and_its_scales():
    p = je.paper_params()
    net = je.LearnedFeedforward.spatial(p)
    assert net.sizes == (34, 32, 32, 4) and net.features == "3d"
    assert len(SPATIAL_FEATURES) == 34 and len(set(SPATIAL_FEATURES)) == 34
    ins, outs = spatial_scales(p)
    # every unit written out: T = 1/|z_w|, L = g_h T^2, V = g_h T, hover thrust per thruster,
    # the yaw torque of 1/T^2, the stick limits, each channel's inertia over its arm
    T = 1.0 / abs(p.z_w)
    L, V, F = p.g_h * T**2, p.g_h * T, p.m_s * p.g_s / 4
    rx, ry = p.ixx_s / p.arm, p.iyy_s / p.arm
    want = dict(t=T, x_s=L, y_s=L, z_s=L, vx_s=V, vy_s=V, vz_s=V, phi_s=1, theta_s=1, psi_s=1,
                p_s=1 / T, q_s=1 / T, r_s=1 / T, f1=F, f2=F, f3=F, f4=F, n=p.izz_s / T**2,
                coll_ref=p.theta_hover, roll_ref=p.roll_max, pitch_ref=p.pitch_max,
                yaw_ref=p.yaw_max, i1_roll=rx / T, i2_roll=rx, i1_pitch=ry / T, i2_pitch=ry,
                i1_yaw=p.izz_s / T, i2_yaw=p.izz_s, h_d=L, dh_d=V, phi_d=1, dphi_d=1 / T,
                theta_d=1, dtheta_d=1 / T)
    assert set(want) == set(SPATIAL_FEATURES)
    np.testing.assert_allclose(ins, [want[k] for k in SPATIAL_FEATURES], rtol=1e-14)
    assert outs == ((p.coll_max - p.coll_min) / 2, (p.roll_max - p.roll_min) / 2,
                    (p.pitch_max - p.pitch_min) / 2, (p.yaw_max - p.yaw_min) / 2)
    assert je.LearnedFeedforward.for_dims(3, p, key=3).in_scale == ins
    assert je.LearnedFeedforward.for_dims(2, p).features == "planar"


def _numpy_features(r, tr):
    """The 3-D features of every input step, rebuilt in NumPy from the rollout without the
    network (its reference sticks; Eq. 10's integrals by their exact update; the cubic and the
    two lines of section 14's trajectory)."""
    n = r.f1.shape[0]
    t, dt = np.asarray(r.t[:n], float), 0.01
    s = r.spacecraft
    state = [np.asarray(getattr(s, k), float)[:n] for k in
             ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r")]
    thrust = [np.asarray(getattr(r, k), float) for k in ("f1", "f2", "f3", "f4", "n_yaw")]
    refs = [np.asarray(getattr(r, f"delta_{k}ref"), float) for k in ("coll", "roll", "pitch",
                                                                       "yaw")]

    def integrals(u):
        i1, i2 = np.zeros(n), np.zeros(n)
        for k in range(1, n):
            i2[k] = i2[k - 1] + i1[k - 1] * dt + u[k - 1] * dt**2 / 2
            i1[k] = i1[k - 1] + u[k - 1] * dt
        return [i1, i2]
    ints = (integrals(thrust[0] - thrust[1]) + integrals(thrust[2] - thrust[3])
            + integrals(thrust[4]))
    z0, tf, phi0, th0 = tr["z0"], tr["tf"], tr["phi0"], tr["pitch0"]
    a2, a3 = 3 * (0 - z0) / tf**2, -2 * (0 - z0) / tf**3
    des = [-(z0 + a2 * t**2 + a3 * t**3), -(2 * a2 * t + 3 * a3 * t**2),
           phi0 - phi0 / tf * t, np.full(n, -phi0 / tf), th0 - th0 / tf * t,
           np.full(n, -th0 / tf)]
    return np.stack([t] + state + thrust + refs + ints + des, axis=-1)


def test_a_hand_set_network_shifts_the_four_reference_sticks_by_its_output(x64):
    p, tr = je.paper_params(), je.landing_trajectory_3d(**TRAJ)
    g, net = je.default_gains_3d("feedback"), _net(last=0.2)
    plain = je.simulate(tr, g, p, **FB)
    r = je.simulate(tr, g, p, learned=net, **FB)
    untrained = je.simulate(tr, g, p, learned=_net(), **FB)     # dropped: bit for bit
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(untrained)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the spacecraft side does not see the helicopter: the same flight, the same features
    np.testing.assert_array_equal(np.asarray(r.z_s), np.asarray(plain.z_s))
    x = _numpy_features(plain, TRAJ) / np.asarray(net.in_scale)
    for k, d in enumerate(net.layers):
        x = x @ np.asarray(d.weight, float).T + np.asarray(d.bias, float)
        x = np.tanh(x) if k < len(net.layers) - 1 else x
    shift = x * np.asarray(net.out_scale)
    assert np.all(np.max(np.abs(shift), axis=0) > 1e-3)
    for i, name in enumerate(("coll", "roll", "pitch", "yaw")):
        got = (np.asarray(getattr(r, f"delta_{name}ref"), float)
               - np.asarray(getattr(plain, f"delta_{name}ref"), float))
        np.testing.assert_allclose(got, shift[:, i], rtol=1e-11, atol=1e-15, err_msg=name)
    for k in ("z_h", "phi_h", "theta_h", "psi_h"):          # the helicopter did move
        assert np.max(np.abs(np.asarray(getattr(r, k) - getattr(plain, k)))) > 1e-5, k


CASES = {
    "paper-desired": (je.landing_trajectory_3d(**TRAJ), dict(mode="paper")),
    "feedback-spacecraft-catch-up": (je.landing_trajectory_3d(**TRAJ), {**FB, "catch_up": 3}),
}
# (the divert with track="position" flies a trained network in test_tuning3d.py's divert
# fixture, `tune --dims 3 --scenario divert --learned mlp`)


@pytest.mark.parametrize("case", list(CASES))
def test_in_the_loop_an_untrained_3d_network_adds_exactly_zero(x64, case):
    """A traced zero last layer (no `elide_untrained`): the rollout without the network, up
    to XLA's FMA contraction; `simulate` drops a concrete untrained one (bit for bit)."""
    from jaxemu.engine.observers3d import SaveRollout3D
    from jaxemu.engine.simulation3d import landing_loop_3d
    traj, kw = CASES[case]
    p = je.paper_params()
    law = je.make_law_3d(kw["mode"], je.default_gains_3d(kw["mode"]))
    opts = je.Options.make(**{k: v for k, v in kw.items() if k != "mode"})
    fly = jax.jit(lambda n: je.rollout(landing_loop_3d(traj, law, p, opts, learned=n), p, 200,
                                       observer=SaveRollout3D()))
    plain, learned = fly(None), fly(_net())
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(learned)):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-13)


def _loss(net, traj):
    e = je.streaming_errors(traj, je.default_gains_3d("feedback"), je.paper_params(),
                            learned=net, n_steps=200, **FB)
    return e.rms_ez**2 + e.rms_ephi**2 + e.rms_etheta**2 + e.rms_epsi**2


def test_the_gradient_reaches_the_3d_weights_as_finite_differences_say(x64):
    net, traj = _net(last=0.05), je.landing_trajectory_3d(**TRAJ)
    grad = jax.jit(jax.grad(_loss))(net, traj)
    loss = jax.jit(_loss)
    # central differences, h = 1e-6 on O(0.1..1) weights (no stick saturates): rel 1e-5
    for get, idx in ((lambda n: n.layers[0].weight, (2, 30)), (lambda n: n.layers[2].weight,
                                                               (2, 1)),
                     (lambda n: n.layers[2].bias, (3,))):
        h = 1e-6
        moved = lambda s: eqx.tree_at(get, net, get(net).at[idx].add(s))
        fd = (loss(moved(h), traj) - loss(moved(-h), traj)) / (2 * h)
        gv = get(grad)[idx]
        assert abs(float(gv)) > 1e-8
        assert float(gv) == pytest.approx(float(fd), rel=1e-5, abs=1e-12)


def test_monte_carlo_flies_the_3d_network_as_simulate_does(x64):
    """Zero spreads, no gusts: each scenario's metrics are `simulate`'s with the network."""
    from jaxemu.montecarlo import METRICS_3D
    net = _net(last=0.1)
    dist = je.ScenarioDist3D(z0=(-8.0, -4.0), phi0=(-0.3, 0.3), tf=(2.0, 2.0),
                             pitch0=(-0.3, 0.3)).replace(
        gust_w=0.0, gust_v=0.0, **{k: 0.0 for k in ("c_atm", "m_h", "z_w", "k12", "k13",
                                                     "act_a0", "k14", "k15", "k16", "k17",
                                                     "k_qz", "x_u")})
    g, p = je.default_gains_3d("feedback"), je.paper_params()
    r = je.monte_carlo(jax.random.PRNGKey(2), 2, g, dist=dist, learned=net.to_json(), **FB)
    assert r.info["learned"].startswith("mlp 34-6-6-4 tanh (3d features)")
    for i in range(2):
        tr = je.landing_trajectory_3d(*(r.inputs[k][i] for k in ("z0", "phi0", "pitch0", "tf")))
        e = je.tracking_errors(je.simulate(tr, g, p, learned=net, n_steps=200, **FB))
        for k in METRICS_3D:
            assert r.metrics[k][i] == pytest.approx(float(getattr(e, k)), rel=1e-12,
                                                    abs=1e-15), (k, i)


def test_a_network_of_the_other_dimension_is_refused_before_compiling(tmp_path):
    from jaxemu.io.gainsfile import GainsFileError, load_gains_file, write_gains_file
    p = je.paper_params()
    planar, spatial = je.LearnedFeedforward.planar(p), _net()
    tr3, tr2 = je.landing_trajectory_3d(**TRAJ), je.landing_trajectory(-10.0, 0.3, 2.0)
    with pytest.raises(ValueError, match=r"network for the planar layer \('planar' features, "
                                         r"sizes \[17, 32, 32, 2\]\) is given to a 3-D"):
        je.simulate(tr3, je.default_gains_3d("feedback"), p, learned=planar, **FB)
    with pytest.raises(ValueError, match="network for the 3-D layer .* to a planar scenario"):
        je.simulate(tr2, je.default_gains("feedback"), p, learned=spatial.to_json(), **FB)
    with pytest.raises(ValueError, match="network for the planar layer"):
        write_gains_file(str(tmp_path / "g.json"), "feedback", je.default_gains_3d("feedback"),
                         {"learned": planar})
    assert not (tmp_path / "g.json").exists()
    path = tmp_path / "g3.json"
    write_gains_file(str(path), "feedback", je.default_gains_3d("feedback"),
                     {"learned": _net(last=0.1)})
    gf = load_gains_file(str(path))
    assert gf["dims"] == 3 and gf["options"]["learned"] == _net(last=0.1).to_json()
    from jaxemu.cli.montecarlo import _inputs, parser      # the CLI takes it, nothing refused
    inp = _inputs(parser().parse_args(["--n", "8", "--gains", str(path), "--adapt", "none"]))
    assert inp["opts"]["learned"] == gf["options"]["learned"]
    raw = json.loads(path.read_text())
    raw["dims"] = 2
    raw["gains"] = dict(zip(je.Gains._fields, je.default_gains("feedback")))
    path.write_text(json.dumps(raw))
    with pytest.raises(GainsFileError, match="network for the 3-D layer"):
        load_gains_file(str(path))
    bad = jnp.asarray(np.full((4, 6), np.nan))
    with pytest.raises(ValueError, match="must be finite"):
        je.simulate(tr3, je.default_gains_3d("feedback"), p,
                    learned=eqx.tree_at(lambda n: n.layers[-1].weight, spatial, bad), **FB)
