"""tuning.bound: the best stick sequence found on one landing, its flight checked against an
independent plant (plain NumPy, solve_ivp), and its command line."""
import json
import math

import numpy as np
import pytest

import jaxemu as je
from benchmarks.identify import helicopter_rhs
from conftest import run_main
from tuning.bound import main, stick_bound

#: A short feasible landing (6 |z0| / tf^2 = 11.25 m/s^2 of the 12 allowed): the steep start
#: whose first-second transient the PID cannot catch.
Z0, PHI0, TF = -30.0, 0.3, 4.0


@pytest.fixture(scope="module")
def bound():
    return stick_bound(je.landing_trajectory(Z0, PHI0, TF), je.default_gains("feedback"),
                       je.paper_params(), mode="feedback",
                       options={"reference": "spacecraft"}, iters=40)


def _fly_numpy(coll, roll, p, dt=0.01):
    """The helicopter of docs/model.md section 3 from section 6's initial state, each stick
    held over its step, integrated by solve_ivp (DOP853, rtol 1e-10): (h, phi) per sample."""
    from scipy.integrate import solve_ivp
    th_h = (p.m_h * p.g_h / p.k_nl + p.c_atm**2 / 2.0) * 3.0 / p.c_atm**3
    x = np.array([-Z0, 0.0, PHI0, 0.0, th_h, 0.0, 0.0, 0.0])
    out = [x[[0, 2]]]
    for c, r in zip(coll, roll):
        x = solve_ivp(helicopter_rhs, (0.0, dt), x, method="DOP853", rtol=1e-10, atol=1e-12,
                      args=(float(c), float(r), p)).y[:, -1]
        out.append(x[[0, 2]])
    return np.array(out)


def test_the_best_sequence_flies_as_an_independent_plant_says_and_beats_the_law(bound, x64):
    """The optimised sticks, replayed through a NumPy plant integrated by solve_ivp, give the
    errors the bound reports to RK4's truncation error (measured 6.8e-8 m, 1.4e-9 rad); they lie
    inside the stick limits; and they reach well under the law's max|e_z| (measured 10.1x:
    0.0022 m against 0.0218 m)."""
    p = je.paper_params()
    law, b = bound["law"], bound["bound"]
    hp = _fly_numpy(b["coll"], b["roll"], p)
    r = je.simulate(je.landing_trajectory(Z0, PHI0, TF), je.default_gains("feedback"), p,
                    mode="feedback", reference="spacecraft")
    z_s, phi_s = np.asarray(r.z_s, float), np.asarray(r.phi_s, float)
    ez, ephi = -hp[:, 0] - z_s, hp[:, 1] - phi_s
    np.testing.assert_allclose(ez, b["e_z"], rtol=0, atol=5e-7)
    np.testing.assert_allclose(ephi, b["e_phi"], rtol=0, atol=1e-8)
    assert b["max_ez"] == pytest.approx(np.max(np.abs(ez)), abs=5e-7)
    assert np.all((b["coll"] >= p.coll_min) & (b["coll"] <= p.coll_max))
    assert np.all((b["roll"] >= p.roll_min) & (b["roll"] <= p.roll_max))
    assert b["q"] > 0 and b["max_ez"] < 0.2 * law["max_ez"], (b["max_ez"], law["max_ez"])


def test_the_law_side_is_the_rollouts_own_errors(bound):
    """The law's errors are tracking_errors' of the float64 rollout, to rounding."""
    import jax
    with jax.enable_x64(True):
        e = je.tracking_errors(je.simulate(je.landing_trajectory(Z0, PHI0, TF),
                                           je.default_gains("feedback"), je.paper_params(),
                                           mode="feedback", reference="spacecraft"))
    assert bound["law"]["max_ez"] == pytest.approx(float(e.max_ez), rel=1e-12)
    assert bound["law"]["max_ephi"] == pytest.approx(float(e.max_ephi), rel=1e-12)
    assert len(bound["t"]) == len(bound["law"]["e_z"]) == round(TF / 0.01) + 1


def test_cli_writes_json_and_png(tmp_path, capsys):
    js, png = tmp_path / "b.json", tmp_path / "b.png"
    rc, out, err = run_main(main, ["--z0", str(Z0), "--phi0", str(PHI0), "--tf", str(TF),
                                   "--iters", "40", "--json", str(js), "--plot", str(png)],
                            capsys)
    assert rc == 0, err
    assert "best stick sequence" in out and "upper bound on the floor" in out
    d = json.load(open(js))
    assert d["landing"] == {"z0": Z0, "phi0": PHI0, "tf": TF}
    assert len(d["bound"]["coll"]) == round(TF / 0.01) and math.isfinite(d["bound"]["max_ez"])
    assert png.stat().st_size > 10_000
