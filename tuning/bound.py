"""How close a stick law comes to the best any stick law can do on one planar landing.

    python -m tuning.bound [GAINS.json] [--z0 -165 --phi0 -0.105 --tf 9.2] [--params P.json]
                           [--iters 300] [--json OUT.json] [--plot OUT.png]

The law's rollout (the gains file's mode and options, else the default feedback gains with
reference="spacecraft") gives the spacecraft's flight, which no stick law changes (docs/model.md
sections 2 and 6: the spacecraft is flown by Eq. 6 on its own), and the sticks the law applied.
The collective and roll stick sequences themselves are then optimised, every sample free inside
the stick limits (delta = mid + half tanh(w)), from the law's sticks: L-BFGS (optax) on
||e_z / z_scale||_q + ||e_phi / phi_scale||_q, power means over the state samples, with q raised
4, 8, 16, 32 (a continuation towards the maxima). The helicopter is flown from the initial state
of docs/model.md section 6 by the project's RK4 step (section 6), in float64.

What it gives is an upper bound on the floor: a stick sequence that reaches the reported errors
exists (replay it: the JSON holds it), so no claim that the law's error is forced by the plant
(actuator lag, stick limits) survives a bound far below it; the true floor may be lower still
(a local optimum of a smoothed objective). The result kept is the iterate, among the start and
the end of each q stage, with the smallest max(max|e_z| / z_scale, max|e_phi| / phi_scale).
Nominal plants only (no wind, no estimator, attitude track); planar gains files only.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

__all__ = ["stick_bound", "main"]

#: The q stages of the continuation (power means over the state samples).
Q_STAGES = (4.0, 8.0, 16.0, 32.0)


def _law_rollout(traj, gains, params, mode, options):
    import jaxemu as je
    r = je.simulate(traj, gains, params, mode=mode, **options)
    if bool(je.tracking_errors(r).diverged):
        raise ValueError("the law's rollout failed (diverged): there is no flight to bound")
    return r


def _errors(w, data, dt):
    """(e_z, e_phi) over the samples 1..n of the helicopter flown on the sticks of `w` (n, 2):
    delta = mid + half tanh(w), held over each step (docs/model.md section 6)."""
    import jax
    import jax.numpy as jnp
    from jaxemu.plants.helicopter import Sticks, helicopter_step
    params, x0, z_s, phi_s, mid, half = data[:6]

    def step(x, uk):
        x1 = helicopter_step(x, Sticks(uk[0], uk[1]), params, dt=dt)[0]
        return x1, (x1.h, x1.phi)
    _, (h, ph) = jax.lax.scan(step, x0, mid + half * jnp.tanh(w))
    return -h - z_s[1:], ph - phi_s[1:]


def _objective(w, q, data, dt):
    import jax.numpy as jnp
    ez, ephi = _errors(w, data, dt)
    z_scale, phi_scale = data[6:]
    pmean = lambda x: jnp.mean(jnp.abs(x) ** q) ** (1.0 / q)
    return pmean(ez / z_scale) + pmean(ephi / phi_scale)


def _lbfgs():
    import optax
    return optax.lbfgs()


def _update(w, state, q, data, dt):
    """One L-BFGS step (optax, zoom line search) on `_objective` at exponent q (a traced
    number: one compiled program serves every stage)."""
    import optax
    f = lambda v: _objective(v, q, data, dt)
    value, grad = optax.value_and_grad_from_state(f)(w, state=state)
    d, state = _lbfgs().update(grad, state, w, value=value, grad=grad, value_fn=f)
    return optax.apply_updates(w, d), state


def stick_bound(traj, gains, params, *, mode: str = "feedback", options=None,
                iters: int = 300, z_scale: float = 1e-3, phi_scale: float = 5e-4,
                dt: float = 0.01) -> dict:
    """The law's errors and the optimised stick sequence's on one planar landing `traj` (see
    the module docstring). Returns {"t", "law", "bound"}, each of the last two a dict of
    "max_ez" [m], "max_ephi" [rad], "e_z", "e_phi" (n + 1 samples) and "coll", "roll" (n
    sticks [rad]); "bound" also has "q", the stage it comes from (0: the start)."""
    import jax
    import jax.numpy as jnp
    from jaxemu.plants.helicopter import HelicopterState

    if not (iters >= 1 and z_scale > 0 and phi_scale > 0):
        raise ValueError(f"need iters >= 1, z_scale > 0, phi_scale > 0; got {iters}, "
                         f"{z_scale}, {phi_scale}")
    with jax.enable_x64(True):
        f64 = lambda tree: jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), tree)
        params, gains, traj = f64(params), f64(gains), f64(traj)
        r = _law_rollout(traj, gains, params, mode, dict(options or {}, dt=dt))
        z_s, phi_s = jnp.asarray(r.z_s), jnp.asarray(r.phi_s)
        u_law = jnp.stack([jnp.asarray(r.delta_coll), jnp.asarray(r.delta_roll)], -1)
        lo = jnp.array([params.coll_min, params.roll_min])
        hi = jnp.array([params.coll_max, params.roll_max])
        mid, half = (hi + lo) / 2, (hi - lo) / 2
        x0 = f64(HelicopterState(-z_s[0], 0.0, phi_s[0], 0.0, params.theta_hover, 0.0, 0.0,
                                 0.0))
        data = (params, x0, z_s, phi_s, mid, half, jnp.float64(z_scale), jnp.float64(phi_scale))
        errors = jax.jit(_errors, static_argnames="dt")
        update = jax.jit(_update, static_argnames="dt")

        def summary(w, q):
            ez, ephi = (np.concatenate([[0.0], np.asarray(e)]) for e in errors(w, data, dt=dt))
            u = np.asarray(mid + half * jnp.tanh(w))
            return {"max_ez": float(np.max(np.abs(ez))), "max_ephi": float(np.max(np.abs(ephi))),
                    "e_z": ez, "e_phi": ephi, "coll": u[:, 0], "roll": u[:, 1], "q": q}

        score = lambda s: max(s["max_ez"] / z_scale, s["max_ephi"] / phi_scale)
        ez_law = np.concatenate([[0.0], np.asarray(r.z_h - r.z_s)[1:]])
        ephi_law = np.concatenate([[0.0], np.asarray(r.phi_h - r.phi_s)[1:]])
        law = {"max_ez": float(np.max(np.abs(ez_law))), "max_ephi": float(np.max(np.abs(ephi_law))),
               "e_z": ez_law, "e_phi": ephi_law, "coll": np.asarray(u_law[:, 0]),
               "roll": np.asarray(u_law[:, 1])}
        w = jnp.arctanh(jnp.clip((u_law - mid) / half, -0.999, 0.999))
        best = summary(w, 0.0)
        for q in Q_STAGES:
            state = _lbfgs().init(w)
            for _ in range(iters):
                w, state = update(w, state, jnp.float64(q), data, dt=dt)
            s = summary(w, q)
            if np.isfinite(s["max_ez"]) and score(s) < score(best):
                best = s
    return {"t": np.arange(len(law["e_z"])) * dt, "law": law, "bound": best}


def _inputs(a):
    """(traj, gains, params, mode, options, label) from the command line, checked."""
    import jaxemu as je
    from jaxemu.io.gainsfile import load_gains_file
    from jaxemu.io.paramsfile import load_params_file
    from jaxemu.scenarios.landing import Ranges, feasible
    for name in ("z0", "phi0", "tf"):
        if not np.isfinite(getattr(a, name)):
            raise ValueError(f"--{name} must be finite, got {getattr(a, name)}")
    if not (a.z0 < 0 and a.tf > 0):
        raise ValueError(f"need --z0 < 0 (above the ground, z positive down) and --tf > 0, "
                         f"got {a.z0}, {a.tf}")
    if a.iters < 1:
        raise ValueError(f"--iters must be >= 1, got {a.iters}")
    if not feasible(a.z0, a.tf, Ranges.amax):
        raise ValueError(f"infeasible landing: 6|z0|/tf^2 = {6 * abs(a.z0) / a.tf ** 2:.4g} "
                         f"m/s^2 > amax = {Ranges.amax}")
    params = load_params_file(a.params)["params"] if a.params else je.paper_params()
    if a.gains is None:
        return (je.landing_trajectory(a.z0, a.phi0, a.tf), je.default_gains("feedback"), params,
                "feedback", {"reference": "spacecraft"}, "default feedback gains")
    gf = load_gains_file(a.gains)
    if gf["dims"] != 2:
        raise ValueError(f"{a.gains} is a 3-D gains file: the bound is planar")
    opts = dict(gf["options"])
    if opts.get("track", "attitude") != "attitude":
        raise ValueError(f"{a.gains} tracks {opts['track']!r}: the bound is for the attitude "
                         f"track (e_z, e_phi)")
    if opts.get("adapt", "none") != "none":
        raise ValueError(f"{a.gains} adapts ({opts['adapt']!r}): the bound flies the nominal "
                         f"plant without an estimator")
    return (je.landing_trajectory(a.z0, a.phi0, a.tf), gf["gains"], params, gf["mode"], opts,
            a.gains)


def main(argv=None) -> int:
    from jaxemu.core.jsonio import check_output_paths, png_path, write_json_atomic
    from jaxemu.io.gainsfile import GainsFileError
    ap = argparse.ArgumentParser(prog="python -m tuning.bound",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("gains", nargs="?", help="planar gains file (default: the default feedback "
                    "gains, reference spacecraft)")
    ap.add_argument("--z0", type=float, default=-165.0,
                    help="start height z0 [m] (< 0; default %(default)s: with the defaults of "
                    "--phi0 and --tf the worst held-out landing of the feedback runs with "
                    "the margin flags, docs/bound.md)")
    ap.add_argument("--phi0", type=float, default=-0.105,
                    help="start roll [rad] (default %(default)s)")
    ap.add_argument("--tf", type=float, default=9.2, help="landing time [s] (default %(default)s)")
    ap.add_argument("--params", help="params file (docs/model.md section 12) of the plants")
    ap.add_argument("--iters", type=int, default=300,
                    help="L-BFGS iterations per q stage (default %(default)s)")
    ap.add_argument("--json", dest="json_out", help="write both stick sequences and errors here")
    ap.add_argument("--plot", help="write the figure here (PNG)")
    a = ap.parse_args(argv)
    try:
        check_output_paths(json=a.json_out, plot=a.plot and png_path(a.plot))
        traj, gains, params, mode, opts, label = _inputs(a)
    except (GainsFileError, ValueError, KeyError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    dt = float(opts.pop("dt", 0.01))             # the file's step, if it has one
    res = stick_bound(traj, gains, params, mode=mode, options=opts, iters=a.iters, dt=dt)
    law, b = res["law"], res["bound"]
    print(f"landing z0 {a.z0:g} m, phi0 {a.phi0:g} rad, tf {a.tf:g} s; law: {label} ({mode})")
    print(f"{'':22} {'max|e_z| m':>11} {'max|e_phi| rad':>15}")
    print(f"{'the law':22} {law['max_ez']:>11.4g} {law['max_ephi']:>15.4g}")
    print(f"{'best stick sequence':22} {b['max_ez']:>11.4g} {b['max_ephi']:>15.4g}"
          f"   (q {b['q']:g}; an upper bound on the floor)")
    if a.json_out:
        tolist = lambda d: {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                            for k, v in d.items()}
        write_json_atomic(a.json_out, {"landing": {"z0": a.z0, "phi0": a.phi0, "tf": a.tf},
                                       "law": label, "mode": mode, "options": opts,
                                       "dt": dt, "t": res["t"].tolist(),
                                       "law_flight": tolist(law), "bound": tolist(b)})
        print("wrote", a.json_out)
    if a.plot:
        from jaxemu.io.plots import plot_bound
        print("wrote", plot_bound(res, a.plot, f"z0 {a.z0:g} m, phi0 {a.phi0:g} rad, "
                                                f"tf {a.tf:g} s: {label} against the best "
                                                f"stick sequence found"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
