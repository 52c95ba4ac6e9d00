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
the segments' scaled initial states. They are solved with optimistix: Gauss-Newton, then
Levenberg-Marquardt from there if it did not converge (forward-mode Jacobian, normal
equations by Cholesky). The body is an integrator in h, phi and y, so one open-loop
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
"""
from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .excitation import hold_intervals
from ..io.flightlog import FlightLog
from ..plants.helicopter import HelicopterState, Sticks, helicopter_dynamics
from ..core.integrate import rk4_step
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
    """States at the segment's L samples and after its last interval."""
    def interval(x, inp):
        c, r, hk = inp
        u = Sticks(c, r)
        xn = x
        for j in range(hk.shape[0]):
            xn = rk4_step(helicopter_dynamics, xn, u, params, hk[j])
        return xn, x
    last, xs = jax.lax.scan(interval, HelicopterState(*x0), (coll, roll, h))
    return jnp.stack(list(xs), -1), jnp.stack(list(last))


def _with(params0: Params, free, u) -> Params:
    """params0 with each free constant times (1 + u_i) (traceable: no validation)."""
    import dataclasses
    return dataclasses.replace(params0, **{n: getattr(params0, n) * (1.0 + u[i])
                                           for i, n in enumerate(free)})


def output_error(u, xi, seg: Segments, params0: Params, free, sigma, continuity_weight):
    """The residual vector (outputs / sigma, continuity) for relative constant changes u and
    scaled segment states xi (S, 8)."""
    params = _with(params0, free, u)
    x0 = jnp.asarray(seg.x_init) + xi * STATE_SCALES
    xs, last = jax.vmap(lambda a, c, r, h: _simulate_segment(a, c, r, h, params))(
        x0, seg.coll, seg.roll, seg.h)
    pred = jnp.stack([-xs[..., 0], xs[..., 2], xs[..., 6], xs[..., 4]], -1)
    meas = jnp.asarray(seg.meas)
    if not np.any(np.isfinite(seg.meas[..., 3])):
        pred, meas, sigma = pred[..., :3], meas[..., :3], sigma[:3]
    ok = jnp.isfinite(meas)
    out = jnp.where(ok, (jnp.where(ok, meas, 0.0) - pred) / sigma, 0.0)
    nxt = jnp.concatenate([x0[1:], x0[-1:]], 0)
    cont = jnp.where(jnp.asarray(seg.link)[:, None], (last - nxt) / STATE_SCALES, 0.0)
    return jnp.concatenate([out.reshape(-1), continuity_weight * cont.reshape(-1)])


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


def _solve(fn, y0, max_steps, rtol, atol, method="auto"):
    """optimistix least squares: Gauss-Newton ("gauss-newton"), Levenberg-Marquardt
    ("levenberg-marquardt"), or "auto": Gauss-Newton, then Levenberg-Marquardt from where it
    stopped if it did not converge (measured: Gauss-Newton takes 13 steps on 2 x 30 s logs
    20 % off the defaults where Levenberg-Marquardt's damping takes 221)."""
    import lineax as lx
    import optimistix as optx
    lin = lx.Normal(lx.Cholesky())
    solvers = {"gauss-newton": [optx.GaussNewton(rtol=rtol, atol=atol, linear_solver=lin)],
               "levenberg-marquardt": [optx.LevenbergMarquardt(rtol=rtol, atol=atol,
                                                               linear_solver=lin)]}
    solvers["auto"] = solvers["gauss-newton"] + solvers["levenberg-marquardt"]
    if method not in solvers:
        raise ValueError(f"method must be one of {sorted(solvers)}, got {method!r}")
    y, steps = y0, 0
    for solver in solvers[method]:
        sol = optx.least_squares(fn, solver, y, max_steps=max_steps, throw=False,
                                 options={"jac": "fwd"})
        steps += int(sol.stats["num_steps"])
        ok = sol.result == optx.RESULTS.successful and all(
            bool(jnp.all(jnp.isfinite(v))) for v in jax.tree_util.tree_leaves(sol.value))
        if all(bool(jnp.all(jnp.isfinite(v))) for v in jax.tree_util.tree_leaves(sol.value)):
            y = sol.value
        if ok:
            break
    return y, steps


def identify(logs, params0: Params, free=DEFAULT_FREE, *, dt: float = 0.01,
             segment: float = 5.0, sigma=None, threshold: float = 0.5,
             continuity_weight: float = 1e3, max_steps: int = 100,
             tol: float = 1e-7, method: str = "auto") -> Identification:
    """Fit the free constants of the helicopter to `logs` (`FlightLog`s); see the module
    docstring. sigma: the noise sigmas of z [m], phi [rad], y [m], theta0 [rad] (default
    0.02, 0.002, 0.02, 0.002: the synthetic flights' defaults; only their ratios matter for
    the fit, the residual variance scales the covariance). Runs in float64."""
    free = tuple(free)
    unknown = [n for n in free if n not in FIELDS]
    if unknown or not free:
        raise ValueError(f"free must name Params fields, got {list(free)}")
    if not logs:
        raise ValueError("identify needs at least one flight log")
    t0 = time.perf_counter()
    sig = np.asarray(sigma if sigma is not None else (0.02, 0.002, 0.02, 0.002), float)
    with jax.enable_x64(True):
        p0 = validate_params(jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64),
                                                    params0))
        seg = prepare_segments(logs, params0, dt=dt, segment=segment)
        S, nf = seg.x_init.shape[0], len(free)
        res = jax.jit(lambda u, xi: output_error(u, xi, seg, p0, free, jnp.asarray(sig),
                                                 continuity_weight))
        xi0 = jnp.zeros((S, 8))
        # which combinations the data can tell apart: decided at the prior, with the residuals
        # in units of the noise (sigma^2 = 1), from the state-reduced Jacobian
        eye = jnp.eye(nf)
        sv0, V0, *_ = _uncertainty(res, jnp.zeros(nf), xi0, eye, sig, s2=1.0)
        ident0 = math.sqrt(1.0) / np.maximum(sv0, 1e-300) <= threshold
        keep = jnp.asarray(V0[ident0].T) if not ident0.all() else eye
        (w, xi), steps = _solve(lambda y, _: res(keep @ y[0], y[1]),
                                (jnp.zeros(keep.shape[1]), xi0), max_steps, tol, tol, method)
        u = np.asarray(keep @ w)
        _, _, _, _, cov_w, s2, _ = _uncertainty(res, w, xi, keep, sig)
        cov_u = np.asarray(keep) @ cov_w @ np.asarray(keep).T
        # the report: all directions at the solution, with the residual variance
        sv, V, rel, _, _, _, _ = _uncertainty(res, jnp.asarray(u), xi, eye, sig, s2=s2)
        ident = rel <= threshold
        if not ident0.all():
            # the held directions stay held (they were not fitted), whatever the solution says
            held = V0[~ident0]
            ident = ident & ~np.any(np.abs(V @ held.T) > 0.5, axis=1)
        params = _with(p0, free, jnp.asarray(u))
        r = np.asarray(res(jnp.asarray(u), xi))
        preds = _predictions(logs, seg, params, xi)
    base = np.array([abs(float(getattr(params0, n))) for n in free])
    std_u = np.sqrt(np.maximum(np.diag(cov_u), 0.0))
    std = {n: float(base[i] * std_u[i]) for i, n in enumerate(free)}
    d = np.where(std_u > 0, std_u, 1.0)
    corr = cov_u / np.outer(d, d)
    fit = _fit_stats(preds)
    fitted = validate_params(jax.tree_util.tree_map(lambda v: float(v), params))
    return Identification(fitted, free, std, corr, fit, sv, V, ident, rel,
                          float(math.sqrt(s2)), steps, time.perf_counter() - t0, preds)


def _uncertainty(res, w, xi, basis, sig, s2=None):
    """Singular values and directions of the scaled reduced Jacobian of the constants, the
    relative 1-sigma of each direction, (unused), the covariance of w, all scaled by the
    residual variance s2 (default: the residuals' own, sum of squares / degrees of
    freedom), s2 and the Jacobian."""
    S = xi.shape[0]
    f = lambda y: res(basis @ y[: basis.shape[1]], y[basis.shape[1]:].reshape(S, 8))
    y = jnp.concatenate([w, xi.reshape(-1)])
    J = np.asarray(jax.jacfwd(f)(y))
    r = np.asarray(f(y))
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
    x0 = jnp.asarray(seg.x_init) + xi * STATE_SCALES
    xs, _ = jax.vmap(lambda a, c, r, h: _simulate_segment(a, c, r, h, params))(
        x0, seg.coll, seg.roll, seg.h)
    xs = np.asarray(xs)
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


def _fit_stats(preds) -> dict:
    out, n = {}, 0
    for k in ("z", "phi", "y", "theta0"):
        r = np.concatenate([p[k] - p[k + "_model"] for p in preds])
        r = r[np.isfinite(r)]
        if r.size:
            out[f"rms_{k}"] = float(np.sqrt(np.mean(r**2)))
            n += r.size
    out["n_samples"] = int(n)
    return out
