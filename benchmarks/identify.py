"""Wall time of one identification from flight logs (issue: 3 logs of 60 s at 50 Hz in under
60 s on a 2-core CPU, compile included; compile reported apart), and the coverage of its
reported sigmas.

    python -m benchmarks.identify [--smoke] [--logs 3] [--seconds 60]
    python -m benchmarks.identify --coverage N [--logs 2] [--seconds 30] [--smoke]

Synthesizes the logs (a helicopter 10 % off the paper's constants, the hover-hold pilot and
the default excitation, `jaxemu.analysis.excitation`), then runs `jaxemu.analysis.identification.identify`
twice in one process with a persistent XLA compilation cache in a fresh directory: the first
call compiles and runs, the second finds every program in the cache, so it times the solve
alone and first - second is the compile. The peer, measured in the same run, is one forward
evaluation of the output-error residuals at the prior (the cost unit of a solver step).

--coverage N: are the reported sigmas honest? The same helicopter (TRUTH) flies the same
flights once, integrated independently of jaxemu (scipy's solve_ivp, DOP853, rtol 1e-10, of
docs/model.md section 3 written here in NumPy; a hover-hold pilot plus a PRBS and a chirp on
the collective and a PRBS on the roll stick, the sticks held from each log time to the next,
a jittered time base), then N noise seeds each draw fresh measurement noise (0.02 m, 0.002
rad, 0.02 m) and fresh missing cells (5 %) on those flights, and each is identified from the
paper's constants. Per constant: the fraction of seeds whose truth lies within 1 and within
2 reported sigmas (a Gaussian estimate with honest sigmas: 68 % and 95 %), the mean and the
spread of (estimate - truth) / sigma (0 and 1). Results in
benchmarks/results/identify_coverage.json.
"""
from __future__ import annotations

import argparse
import math
import tempfile
import time

import jax
import numpy as np

from .campaign import cpu_model
from .common import write_results

TRUTH = {"act_a1": 1.1, "act_a0": 0.9, "act_b0": 0.92, "k_nl": 1.08, "z_w": 0.9, "y_v": 1.15,
         "k12": 0.93, "k13": 1.1}


def helicopter_rhs(t, x, coll, roll, p, tau_roll=0.0, wind_y=0.0):
    """docs/model.md section 3 in plain NumPy; with tau_roll > 0 a first-order roll actuator
    lag (state x[8], the roll stick the rotor sees) and wind_y a steady lateral wind [m/s]:
    two effects the identified model lacks."""
    h, v, phi, q, th, dth, y, vy = x[:8]
    gam = p.k_nl * (p.c_atm**3 / 3.0 * th - p.c_atm**2 / 2.0)
    roll_rotor = x[8] if tau_roll > 0 else roll
    dx = [v, gam * math.cos(phi) / p.m_h - p.g_h + p.z_w * v,
          q, -p.k13 * q + p.k12 * roll_rotor,
          dth, -p.act_a1 * dth - p.act_a0 * th + p.act_b0 * coll,
          vy, gam * math.sin(phi) / p.m_h + p.y_v * (vy - wind_y)]
    return dx + ([(roll - x[8]) / tau_roll] if tau_roll > 0 else [])


def reference_flight(p, seconds: float, seed: int, *, rate: float = 50.0, jitter: float = 0.3,
                     h0: float = 50.0, tau_roll: float = 0.0, wind_y: float = 0.0):
    """(t, coll, roll, states (N, 8)) of one flight integrated by solve_ivp, independent of
    jaxemu (module docstring): a hover-hold pilot plus a PRBS and a chirp on the collective
    and a PRBS on the roll stick, the sticks held from each log time to the next (docs/model.md
    section 12's zero-order hold at the log's own, jittered, rate), each interval integrated
    by solve_ivp (DOP853, rtol 1e-10), the states sampled at the log's times. `tau_roll`,
    `wind_y`: effects the identified model lacks (`helicopter_rhs`)."""
    from scipy.integrate import solve_ivp
    rng = np.random.default_rng(1000 + seed)
    n = int(round(seconds * rate)) + 1
    t = np.arange(n) / rate
    t[1:-1] += jitter * rng.uniform(-1.0, 1.0, n - 2) / rate
    bc = rng.choice([-1.0, 1.0], int(seconds / 0.4) + 2)
    br = rng.choice([-1.0, 1.0], int(seconds / 0.3) + 2)
    lr = math.log(5.0 / 0.1)                       # chirp 0.1 -> 5 Hz
    chirp = np.sin(2 * math.pi * 0.1 * seconds / lr * (np.exp(t / seconds * lr) - 1))
    ex_c = 0.03 * bc[(t / 0.4).astype(int)] + 0.02 * chirp
    ex_r = 0.02 * br[(t / 0.3).astype(int)]
    th_h = (p.m_h * p.g_h / p.k_nl + p.c_atm**2 / 2.0) * 3.0 / p.c_atm**3
    trim = p.act_a0 * th_h / p.act_b0
    x = np.array([h0, 0, 0, 0, th_h, 0, 0, 0] + ([0.0] if tau_roll > 0 else []), float)
    X, coll, roll, integ = np.zeros((n, 8)), np.zeros(n), np.zeros(n), 0.0
    for k in range(n):
        X[k] = x[:8]
        e = h0 - x[0]
        coll[k] = trim + 0.05 * e - 0.04 * x[1] + 0.01 * integ + ex_c[k]
        roll[k] = (-0.02 * x[6] - 0.05 * x[7] - x[2]) - 0.2 * x[3] + ex_r[k]
        if k < n - 1:
            x = solve_ivp(helicopter_rhs, (t[k], t[k + 1]), x, method="DOP853", rtol=1e-10,
                          atol=1e-12,
                          args=(coll[k], roll[k], p, tau_roll, wind_y)).y[:, -1]
            integ += e * (t[k + 1] - t[k])
    return t, coll, roll, X


def noisy_log(flight, seed: int, *, noise=(0.02, 0.002, 0.02), missing: float = 0.05,
              name: str = ""):
    """A FlightLog of a reference flight with fresh noise and missing cells (seeded)."""
    from jaxemu.io.flightlog import FlightLog
    t, coll, roll, X = flight
    rng = np.random.default_rng(seed)
    meas = []
    for i, v in enumerate((-X[:, 0], X[:, 2], X[:, 6])):
        v = v + noise[i] * rng.standard_normal(len(t))
        v[rng.random(len(t)) < missing] = np.nan
        meas.append(v)
    return FlightLog(t, coll, roll, *meas, np.full(len(t), np.nan), name)


def coverage(n_seeds: int, logs: int, seconds: float, progress=print) -> dict:
    """The coverage study of the module docstring: per constant the fractions within 1 and 2
    sigma, the mean and spread of the normalised errors, and the per-seed values."""
    import jaxemu as je
    from jaxemu.analysis.identification import identify
    p0 = je.paper_params()
    truth = p0.replace(**{k: getattr(p0, k) * v for k, v in TRUTH.items()})
    t0 = time.perf_counter()
    flights = [reference_flight(truth, seconds, i) for i in range(logs)]
    t_flights = time.perf_counter() - t0
    names = tuple(TRUTH)
    Z, E, S, times, conv, steps = [], [], [], [], [], []
    for seed in range(n_seeds):
        lg = [noisy_log(f, 7919 * seed + i, name=f"flight{i}") for i, f in enumerate(flights)]
        t0 = time.perf_counter()
        r = identify(lg, p0)
        times.append(time.perf_counter() - t0)
        est = np.array([float(getattr(r.params, k)) for k in names])
        tr = np.array([float(getattr(truth, k)) for k in names])
        sd = np.array([r.std[k] for k in names])
        Z.append((est - tr) / sd)
        E.append(est / tr - 1)
        S.append(sd / np.abs(tr))
        conv.append(bool(r.converged and not r.misfit))
        steps.append(int(r.steps))
        progress(f"seed {seed:3d}: {times[-1]:6.1f} s, {r.steps} steps, max |error/sigma| "
                 f"{np.max(np.abs(Z[-1])):.2f}" + ("" if conv[-1] else "  (not converged or misfit)"))
    Z, E, S = np.array(Z), np.array(E), np.array(S)
    table = {k: {"within_1_sigma": float(np.mean(np.abs(Z[:, i]) <= 1)),
                 "within_2_sigma": float(np.mean(np.abs(Z[:, i]) <= 2)),
                 "mean_error_over_sigma": float(Z[:, i].mean()),
                 "std_error_over_sigma": float(Z[:, i].std(ddof=1)) if len(Z) > 1 else None,
                 "mean_relative_sigma": float(S[:, i].mean()),
                 "rms_relative_error": float(np.sqrt(np.mean(E[:, i] ** 2)))}
             for i, k in enumerate(names)}
    return {"seeds": n_seeds, "logs": logs, "seconds_per_log": seconds, "truth": TRUTH,
            "noise": [0.02, 0.002, 0.02], "missing": 0.05, "jitter": 0.3,
            "flights_s": t_flights, "fit_s": times, "solver_steps": steps,
            "all_converged_no_misfit": bool(all(conv)), "table": table,
            "error_over_sigma": Z.round(4).tolist(),
            "target": "truth within 2 sigma in >= 90 % of seeds for every constant",
            "target_met": bool(all(v["within_2_sigma"] >= 0.9 for v in table.values()))}


def coverage_table(res: dict) -> str:
    lines = [f"{'constant':>9} {'<= 1 sigma':>10} {'<= 2 sigma':>10} {'mean e/s':>9} "
             f"{'std e/s':>8} {'sigma %':>8} {'rms err %':>9}"]
    for k, v in res["table"].items():
        sd = v["std_error_over_sigma"]
        lines.append(f"{k:>9} {100 * v['within_1_sigma']:>9.0f}% {100 * v['within_2_sigma']:>9.0f}% "
                     f"{v['mean_error_over_sigma']:>+9.2f} "
                     f"{(f'{sd:.2f}' if sd is not None else '-'):>8} "
                     f"{100 * v['mean_relative_sigma']:>8.2f} {100 * v['rms_relative_error']:>9.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.identify",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="2 logs of 10 s (coverage: 1 log)")
    ap.add_argument("--logs", type=int, default=None, help="default 3 (coverage: 2)")
    ap.add_argument("--seconds", type=float, default=None, help="default 60 (coverage: 30)")
    ap.add_argument("--coverage", type=int, metavar="N", default=None,
                    help="coverage of the reported sigmas over N noise seeds")
    a = ap.parse_args(argv)
    if a.coverage is not None:
        if a.coverage < 1:
            ap.error("--coverage N needs N >= 1")
        logs, seconds = (1, 10.0) if a.smoke else (2, 30.0)
        logs = a.logs if a.logs is not None else logs
        seconds = a.seconds if a.seconds is not None else seconds
        jax.config.update("jax_enable_x64", True)
        res = coverage(a.coverage, logs, seconds, progress=lambda s: print(s, flush=True))
        import sys
        cmd = "python -m benchmarks.identify " + " ".join(sys.argv[1:] if argv is None else argv)
        print(f"coverage of the reported sigmas: {a.coverage} noise seeds, {logs} x "
              f"{seconds:g} s logs, truth {TRUTH} (`{cmd}`)")
        print(coverage_table(res))
        print(f"target (truth within 2 sigma in >= 90 % of seeds, every constant): "
              f"{'met' if res['target_met'] else 'NOT met'}; fits {np.mean(res['fit_s']):.1f} s "
              f"mean ({res['fit_s'][0]:.1f} s the first, compile included)")
        print("wrote", write_results("identify_coverage", {"cpu": cpu_model(), "command": cmd,
                                                           **res}, a.smoke))
        return 0
    a.logs = 3 if a.logs is None else a.logs
    a.seconds = 60.0 if a.seconds is None else a.seconds
    if a.smoke:
        a.logs, a.seconds = 2, 10.0
    cache = tempfile.mkdtemp(prefix="jaxemu-bench-xla-")
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    import jaxemu as je
    from jaxemu.analysis.excitation import synthesize_flight
    from jaxemu.analysis.identification import identify
    p0 = je.paper_params()
    truth = p0.replace(**{k: getattr(p0, k) * v for k, v in TRUTH.items()})
    logs = [synthesize_flight(truth, seconds=a.seconds, key=jax.random.PRNGKey(s),
                              name=f"flight{s}") for s in range(a.logs)]
    t0 = time.perf_counter()
    r1 = identify(logs, p0)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r2 = identify(logs, p0)
    second = time.perf_counter() - t0
    err = {k: float(getattr(r2.params, k) / getattr(truth, k) - 1) for k in r2.free}
    row = {"cpu": cpu_model(), "logs": a.logs, "seconds_per_log": a.seconds,
           "first_call_s": first, "cached_call_s": second, "compile_s": first - second,
           "solver_steps": int(r2.steps), "relative_errors": err,
           "same_result": bool(all(float(getattr(r1.params, k)) == float(getattr(r2.params, k))
                                   for k in r2.free))}
    print(f"{a.logs} logs x {a.seconds:g} s on {row['cpu']}: first call {first:.1f} s "
          f"(compile and solve), cached {second:.1f} s (solve), compile ~{first - second:.1f} s;"
          f" {r2.steps} solver steps; worst relative error "
          f"{max(abs(v) for v in err.values()):.3g}")
    print("wrote", write_results("identify", row, a.smoke))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
