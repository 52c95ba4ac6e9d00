"""Identification of the helicopter model from flight logs (beyond the paper; docs/model.md section 12).

Output-error fit by multiple shooting. Each log is cut into segments of about `segment`
seconds; every segment starts from a free initial state (all 8 states of docs/model.md section 3) and is
integrated through jaxemu's own helicopter model (RK4 sub-steps of at most dt between
samples, the logged sticks held). The residuals are

  * the measured outputs z, phi, y (and theta0 when logged) minus the model's, each divided by
    its noise sigma, at every sample that has them (empty cells skipped);
  * the continuity of the state between consecutive segments, (x_end,k - x_start,k+1) / s_x
    times `continuity_weight` (s_x: typical sizes of the states).

The unknowns are the free constants as relative changes from `params0` (p = p0 (1 + u)) and
the segments' scaled initial states. They are solved with optimistix: Gauss-Newton (at
most `GN_STEPS` steps), then Levenberg-Marquardt from there if it did not converge
(forward-mode Jacobian, normal equations by Cholesky); a solver's end point is kept only
where the residuals are finite and no larger than before, and `converged` says whether a
solver met its tolerance. The segments' numbers are arguments of the compiled programs, not
constants in them: fits of logs of the same shapes (same free constants, sample counts,
segments) compile once per process. The body is an integrator in h, phi and y, so one open-loop
simulation of a long log drifts with the smallest model error; the free segment states keep
every prediction short.

Uncertainty: the Gauss-Newton covariance sigma^2 (J^T J)^-1 at the solution, with sigma^2 the
residual variance (sum of squares over the degrees of freedom), its constants' block as
absolute 1-sigma (`std`, in the constant's unit) and a correlation matrix.

Identifiability: the singular values of the scaled Jacobian of the constants (relative
changes, with the segment states projected out). A direction v whose 1-sigma, sigma / s_v,
exceeds `threshold` (0.5: a 50 % uncertainty of the combination) is not identifiable: it is
reported, and the fit is repeated with the constants restricted to the other directions, so
that combination stays at its prior value instead of being silently fitted.

Model misfit: the covariance assumes the residuals are the measurement noise. When a
channel's residual RMS exceeds `misfit_factor` (2) times its stated noise sigma, the model
lacks something the logs hold (an unmodelled lag, a wind, a wrong structure): the result says
so (`misfit` True, `noise_ratio` per channel) and its sigmas, scaled by a residual variance
that is not noise, are not an uncertainty to trust. The stated sigmas matter here in
absolute terms (for the fit only their ratios do). A model error the fit partly absorbs can
stay under 2 x the noise while biasing the estimates far beyond their sigmas (measured: a
0.15 s roll-actuator lag, residual 1.7 x the noise in phi, k12 61 % off with a 0.4 % sigma);
it shows as correlated residuals: `residual_acf1`, the lag-1 autocorrelation of each
channel's residuals (white noise: 0 within about 2/sqrt(n); a smooth error e on top of noise
sigma gives about var(e) / (var(e) + sigma^2)); coloured sensor noise raises it too.
"""
from __future__ import annotations

import functools
import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .excitation import held_step, hold_intervals
from .residuals import fit_stats, residual_acf1
from ..io.flightlog import FlightLog
from ..plants.helicopter import HelicopterState, Sticks
from ..core.params import FIELDS, Params, validate_params

__all__ = ["DEFAULT_FREE", "Identification", "identify", "output_error", "STATE_SCALES",
           "prepare_segments"]

#: docs/model.md section 12's default free constants (m_h and c_atm are held).
DEFAULT_FREE = ("act_a1", "act_a0", "act_b0", "k_nl", "z_w", "y_v", "k12", "k13")
#: Typical sizes of the 8 states (h, v, phi, p, theta0, dtheta0, y, v_y) that scale the
#: segment initial states and the continuity residuals.
STATE_SCALES = np.array([1.0, 1.0, 0.01, 0.05, 0.001, 0.02, 1.0, 1.0])


class Segments(NamedTuple):
    """All logs' segments, padded to a common length L (arrays (S, L) or (S, L, M))."""
    coll: Any
    roll: Any
    h: Any            # (S, L, M) sub-step lengths (0: padding)
    meas: Any         # (S, L, 4) measured z, phi, y, theta0 (NaN: missing or padding)
    link: Any         # (S,) True when the next segment continues this one
    x_init: Any       # (S, 8) initial states guessed from the measurements
    start: Any        # (S,) index of the segment's first sample in its log
    log: Any          # (S,) index of its log


def _guess_states(log: FlightLog, idx, params0: Params):
    """Initial states at samples idx from the measurements (interpolated over missing
    cells), velocities by central differences, theta0 at hover when not logged."""
    t = log.t

    def fill(v):
        ok = np.isfinite(v)
        return np.interp(t, t[ok], v[ok]) if ok.sum() >= 2 else np.zeros_like(t)
    h, phi, y = -fill(log.z), fill(log.phi), fill(log.y)
    dv = lambda a: np.gradient(a, t)
    th = fill(log.theta0) if log.has_theta0 else np.full_like(t, float(params0.theta_hover))
    x = np.stack([h, dv(h), phi, dv(phi), th, dv(th) if log.has_theta0 else 0 * t, y, dv(y)], 1)
    return x[idx]


def prepare_segments(logs, params0: Params, *, dt: float, segment: float) -> Segments:
    parts = []
    for li, log in enumerate(logs):
        n = len(log.t)
        rate = (n - 1) / (log.t[-1] - log.t[0])
        L = max(2, int(round(segment * rate)))
        starts = np.arange(0, n - 1, L)
        parts.append((li, log, L, starts))
    L = max(p[2] for p in parts)
    M = max(hold_intervals(log.t, dt)[0] for log in logs)
    coll, roll, hs, meas, link, x0, st, lg = [], [], [], [], [], [], [], []
    for li, log, _, starts in parts:
        n = len(log.t)
        _, h = hold_intervals(log.t, dt)
        h = np.pad(h, ((0, 0), (0, M - h.shape[1])))
        m = np.stack([log.z, log.phi, log.y, log.theta0], 1)
        guess = _guess_states(log, starts, params0)
        for k, s in enumerate(starts):
            idx = np.arange(s, s + L)
            ok = idx < n - 1 if k < len(starts) - 1 else idx < n        # owned samples
            intervals = idx < n - 1
            coll.append(np.where(intervals, log.coll[np.minimum(idx, n - 1)], 0.0))
            roll.append(np.where(intervals, log.roll[np.minimum(idx, n - 1)], 0.0))
            hk = np.zeros((L, M))
            hk[intervals] = h[idx[intervals]]
            hs.append(hk)
            mk = np.full((L, 4), np.nan)
            mk[ok] = m[idx[ok]]
            meas.append(mk)
            link.append(k < len(starts) - 1)
            x0.append(guess[k])
            st.append(s)
            lg.append(li)
    a = lambda v, dt_=float: np.asarray(v, dt_)
    return Segments(a(coll), a(roll), a(hs), a(meas), a(link, bool), a(x0), a(st, int),
                    a(lg, int))


def _simulate_segment(x0, coll, roll, h, params):
    """States at the segment's L samples and after its last interval (each interval one
    `held_step`: one RK4 body in the program, a fit's first call 1.4-3x faster than with the
    sub-steps unrolled, docs/identification.md)."""
    def interval(x, inp):
        c, r, hk = inp
        return held_step(x, Sticks(c, r), params, hk), x
    last, xs = jax.lax.scan(interval, HelicopterState(*x0), (coll, roll, h))
    return jnp.stack(list(xs), -1), jnp.stack(list(last))


def _with(params0: Params, free, u) -> Params:
    """params0 with each free constant times (1 + u_i) (traceable: no validation)."""
    import dataclasses
    return dataclasses.replace(params0, **{n: getattr(params0, n) * (1.0 + u[i])
                                           for i, n in enumerate(free)})


_SEG_ARRAYS = ("coll", "roll", "h", "meas", "link", "x_init")


def _seg_arrays(seg: Segments):
    """The segments' numbers the residuals read (traced arguments, not constants baked into
    the program: fits of logs of the same shapes share their compiled programs)."""
    return tuple(jnp.asarray(getattr(seg, k)) for k in _SEG_ARRAYS)


def _output_error(u, xi, arrays, params0, free, sigma, continuity_weight, theta0: bool):
    coll, roll, h, meas, link, x_init = arrays
    params = _with(params0, free, u)
    x0 = x_init + xi * STATE_SCALES
    xs, last = _simulate_all(x0, coll, roll, h, params)
    pred = jnp.stack([-xs[..., 0], xs[..., 2], xs[..., 6], xs[..., 4]], -1)
    if not theta0:
        pred, meas, sigma = pred[..., :3], meas[..., :3], sigma[:3]
    ok = jnp.isfinite(meas)
    out = jnp.where(ok, (jnp.where(ok, meas, 0.0) - pred) / sigma, 0.0)
    nxt = jnp.concatenate([x0[1:], x0[-1:]], 0)
    cont = jnp.where(link[:, None], (last - nxt) / STATE_SCALES, 0.0)
    return jnp.concatenate([out.reshape(-1), continuity_weight * cont.reshape(-1)])


def output_error(u, xi, seg: Segments, params0: Params, free, sigma, continuity_weight):
    """The residual vector (outputs / sigma, continuity) for relative constant changes u and
    scaled segment states xi (S, 8)."""
    theta0 = bool(np.any(np.isfinite(np.asarray(seg.meas)[..., 3])))
    return _output_error(u, xi, _seg_arrays(seg), params0, tuple(free), jnp.asarray(sigma),
                         continuity_weight, theta0)


def _simulate_all(x0, coll, roll, h, params):
    return jax.vmap(lambda a, c, r, hk: _simulate_segment(a, c, r, hk, params))(
        x0, coll, roll, h)


@functools.lru_cache(maxsize=None)
def _programs(free: tuple, theta0: bool, S: int):
    """The jitted residuals, least-squares function, cost and Jacobian of one problem
    structure (free constants, theta0 logged, S segments): the same function objects for
    every fit of that structure, so that fits of logs of the same shapes compile once. The
    data (segments, prior, sigmas, continuity weight) are arguments."""
    def res(u, xi, data):
        arrays, p0, sig, cw = data
        return _output_error(u, xi, arrays, p0, free, sig, cw, theta0)

    def ls(y, args):                      # optimistix's fn(y, args): y = (w, xi)
        keep, data = args
        return res(keep @ y[0], y[1], data)

    @jax.jit
    def jac(y, basis, data):              # (J, r) in the flat unknowns (w, xi)
        nw = basis.shape[1]
        f = lambda v: res(basis @ v[:nw], v[nw:].reshape(S, 8), data)
        return jax.jacfwd(f)(y), f(y)

    cost = jax.jit(lambda y, args: jnp.sum(ls(y, args) ** 2))
    return jax.jit(res), ls, cost, jac


_predict = jax.jit(lambda x_init, xi, coll, roll, h, params: _simulate_all(
    x_init + xi * STATE_SCALES, coll, roll, h, params)[0])


class Identification(NamedTuple):
    """The result of `identify`."""
    params: Params                # the fitted model (the free constants replaced)
    free: tuple                   # the free constants' names
    std: dict                     # absolute 1-sigma of each free constant
    correlation: Any              # (n_free, n_free)
    fit: dict                     # rms_z, rms_phi, rms_y (, rms_theta0) [m, rad], n_samples
    singular_values: Any          # of the scaled, state-reduced Jacobian of the constants
    directions: Any               # rows: the right singular vectors (relative changes)
    identifiable: Any             # bool per direction
    relative_std_of_direction: Any
    residual_sigma: float         # sqrt of the residual variance (1: the noise model holds)
    steps: int                    # Levenberg-Marquardt steps (all passes)
    seconds: float
    predictions: list             # per log: dict of measured and predicted z, phi, y, theta0
    noise_ratio: dict = {}        # per channel (z, phi, y, theta0): residual RMS / noise sigma
    misfit: bool = False          # some noise_ratio > misfit_factor: the model misfits
    misfit_factor: float = 2.0
    converged: bool = True        # the solver met its tolerance within max_steps
    residual_acf1: dict = {}      # per channel: lag-1 autocorrelation of the residuals


#: Gauss-Newton's step budget in method "auto" before Levenberg-Marquardt takes over.
GN_STEPS = 30


def _solve(fn, args, cost, y0, max_steps, rtol, atol, method="auto"):
    """optimistix least squares of fn(y, args): Gauss-Newton ("gauss-newton"),
    Levenberg-Marquardt ("levenberg-marquardt"), or "auto": Gauss-Newton (at most GN_STEPS
    steps), then Levenberg-Marquardt from where it stopped if it did not converge (measured:
    Gauss-Newton takes 13 steps on 2 x 30 s logs 20 % off the defaults where
    Levenberg-Marquardt's damping takes 221)."""
    import lineax as lx
    import optimistix as optx
    lin = lx.Normal(lx.Cholesky())
    solvers = {"gauss-newton": [optx.GaussNewton(rtol=rtol, atol=atol, linear_solver=lin)],
               "levenberg-marquardt": [optx.LevenbergMarquardt(rtol=rtol, atol=atol,
                                                               linear_solver=lin)]}
    solvers["auto"] = solvers["gauss-newton"] + solvers["levenberg-marquardt"]
    if method not in solvers:
        raise ValueError(f"method must be one of {sorted(solvers)}, got {method!r}")
    y, steps, converged = y0, 0, False
    best = float(cost(y0, args))
    for i, solver in enumerate(solvers[method]):
        # "auto": Gauss-Newton gets at most GN_STEPS steps (it converges in 8-13 where the
        # model fits; where it does not, it wanders without converging)
        n = min(max_steps, GN_STEPS) if method == "auto" and i == 0 else max_steps
        sol = optx.least_squares(fn, solver, y, args=args, max_steps=n, throw=False,
                                 options={"jac": "fwd"})
        steps += int(sol.stats["num_steps"])
        # a solver's end point is kept only where the residuals are finite and no worse:
        # Gauss-Newton can run off to a point of finite unknowns and non-finite residuals
        # (seen on a log the model misfits), from which Levenberg-Marquardt cannot move
        finite = all(bool(jnp.all(jnp.isfinite(v))) for v in jax.tree_util.tree_leaves(sol.value))
        c = float(cost(sol.value, args)) if finite else math.inf
        if math.isfinite(c) and c <= best:
            y, best = sol.value, c
            if sol.result == optx.RESULTS.successful:
                converged = True
                break
    return y, steps, converged


def identify(logs, params0: Params, free=DEFAULT_FREE, *, dt: float = 0.01,
             segment: float = 5.0, sigma=None, threshold: float = 0.5,
             continuity_weight: float = 1e3, max_steps: int = 100,
             tol: float = 1e-7, method: str = "auto",
             misfit_factor: float = 2.0) -> Identification:
    """Fit the free constants of the helicopter to `logs` (`FlightLog`s); see the module
    docstring. sigma: the noise sigmas of z [m], phi [rad], y [m], theta0 [rad] (default
    0.02, 0.002, 0.02, 0.002: the synthetic flights' defaults; only their ratios matter for
    the fit, the residual variance scales the covariance; in absolute terms they decide
    `misfit`: a channel whose residual RMS exceeds misfit_factor times its sigma). Runs in
    float64."""
    free = tuple(free)
    unknown = [n for n in free if n not in FIELDS]
    if unknown or not free:
        raise ValueError(f"free must name Params fields, got {list(free)}")
    if not logs:
        raise ValueError("identify needs at least one flight log")
    t0 = time.perf_counter()
    sig = np.asarray(sigma if sigma is not None else (0.02, 0.002, 0.02, 0.002), float)
    if sig.shape != (4,) or not np.all(np.isfinite(sig) & (sig > 0)):
        raise ValueError(f"sigma must be 4 positive finite noise sigmas (z, phi, y, theta0), "
                         f"got {sigma!r}")
    if not (math.isfinite(misfit_factor) and misfit_factor > 0):
        raise ValueError(f"misfit_factor must be positive and finite, got {misfit_factor!r}")
    with jax.enable_x64(True):
        p0 = validate_params(jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64),
                                                    params0))
        seg = prepare_segments(logs, params0, dt=dt, segment=segment)
        S, nf = seg.x_init.shape[0], len(free)
        theta0 = bool(np.any(np.isfinite(seg.meas[..., 3])))
        _, ls, cost, jac = _programs(free, theta0, S)
        data = (_seg_arrays(seg), p0, jnp.asarray(sig), jnp.asarray(float(continuity_weight)))
        xi0 = jnp.zeros((S, 8))
        # which combinations the data can tell apart: decided at the prior, with the residuals
        # in units of the noise (sigma^2 = 1), from the state-reduced Jacobian
        eye = jnp.eye(nf)
        sv0, V0, *_ = _uncertainty(jac, data, jnp.zeros(nf), xi0, eye, s2=1.0)
        ident0 = math.sqrt(1.0) / np.maximum(sv0, 1e-300) <= threshold
        keep = jnp.asarray(V0[ident0].T) if not ident0.all() else eye
        (w, xi), steps, converged = _solve(ls, (keep, data), cost,
                                           (jnp.zeros(keep.shape[1]), xi0), max_steps, tol,
                                           tol, method)
        u = np.asarray(keep @ w)
        _, _, _, _, cov_w, s2, _ = _uncertainty(jac, data, w, xi, keep)
        cov_u = np.asarray(keep) @ cov_w @ np.asarray(keep).T
        # the report: all directions at the solution, with the residual variance
        sv, V, rel, _, _, _, _ = _uncertainty(jac, data, jnp.asarray(u), xi, eye, s2=s2)
        ident = rel <= threshold
        if not ident0.all():
            # the held directions stay held (they were not fitted), whatever the solution says
            held = V0[~ident0]
            ident = ident & ~np.any(np.abs(V @ held.T) > 0.5, axis=1)
        params = _with(p0, free, jnp.asarray(u))
        preds = _predictions(logs, seg, params, xi)
    base = np.array([abs(float(getattr(params0, n))) for n in free])
    std_u = np.sqrt(np.maximum(np.diag(cov_u), 0.0))
    std = {n: float(base[i] * std_u[i]) for i, n in enumerate(free)}
    d = np.where(std_u > 0, std_u, 1.0)
    corr = cov_u / np.outer(d, d)
    fit = fit_stats(preds)
    ratio = {k: fit[f"rms_{k}"] / float(sig[i])
             for i, k in enumerate(("z", "phi", "y", "theta0")) if f"rms_{k}" in fit}
    fitted = validate_params(jax.tree_util.tree_map(lambda v: float(v), params))
    return Identification(fitted, free, std, corr, fit, sv, V, ident, rel,
                          float(math.sqrt(s2)), steps, time.perf_counter() - t0, preds,
                          ratio, bool(any(v > misfit_factor for v in ratio.values())),
                          float(misfit_factor), bool(converged), residual_acf1(preds))


def _uncertainty(jac, data, w, xi, basis, s2=None):
    """Singular values and directions of the scaled reduced Jacobian of the constants, the
    relative 1-sigma of each direction, (unused), the covariance of w, all scaled by the
    residual variance s2 (default: the residuals' own, sum of squares / degrees of
    freedom), s2 and the Jacobian."""
    y = jnp.concatenate([w, jnp.ravel(xi)])
    J, r = (np.asarray(a) for a in jac(y, jnp.asarray(basis), data))
    nw = basis.shape[1]
    dof = max(int(np.sum(r != 0)) - J.shape[1], 1)
    s2 = float(r @ r / dof) if s2 is None else float(s2)
    Q, R = np.linalg.qr(J)
    Rinv = np.linalg.inv(R)
    cov = s2 * (Rinv @ Rinv.T)
    cov_w = cov[:nw, :nw]
    Jw, Jx = J[:, :nw], J[:, nw:]
    Qx, _ = np.linalg.qr(Jx)
    Jr = Jw - Qx @ (Qx.T @ Jw)
    _, sv, Vt = np.linalg.svd(Jr, full_matrices=False)
    rel = math.sqrt(s2) / np.maximum(sv, 1e-300)
    return sv, Vt, rel, None, cov_w, s2, J


def _predictions(logs, seg: Segments, params, xi):
    xs = np.asarray(_predict(jnp.asarray(seg.x_init), xi, jnp.asarray(seg.coll),
                             jnp.asarray(seg.roll), jnp.asarray(seg.h), params))
    out = []
    for li, log in enumerate(logs):
        n = len(log.t)
        pred = np.full((n, 8), np.nan)
        for k in np.where(seg.log == li)[0]:
            s = seg.start[k]
            cnt = min(xs.shape[1], n - s)
            pred[s:s + cnt] = xs[k, :cnt]
        out.append({"t": log.t, "z": log.z, "phi": log.phi, "y": log.y, "theta0": log.theta0,
                    "z_model": -pred[:, 0], "phi_model": pred[:, 2], "y_model": pred[:, 6],
                    "theta0_model": pred[:, 4], "name": log.name})
    return out
