"""Tracking metrics, validity masks and the failure check, each defined once (docs/model.md section 7).

Every metric is a reduction of one per-sample term over one mask:

    state samples t_0..t_n, mask `valid` (k <= round(tf/dt)):
        e_z = z_h - z_s, e_phi = phi_h - phi_s, e_y = y_h - y_s, guidance = z_s - z_d,
        and the helicopter's roll phi_h -> max |.| and mean of squares (RMS = its root)
    input steps t_0..t_{n-1}, mask `valid_input` (k + 1 <= round(tf/dt): input k acts over
    [t_k, t_k+1], inside the trajectory):
        stick rate^2 ((s_k - s_{k-1})/dt)^2 of both sticks (s_{-1} = s_0), stick excess^2,
        saturated (fraction of steps), min(F1, F2) (smallest thrust)

Two executors apply the same terms and reductions: `accumulate_*` step by step inside the
rollout's scan (`SaveMetrics`, memory independent of the horizon) and `tracking_errors` on a
stored `Rollout` (vectorised over time). The failure check `step_status` is run in the scan
for every rollout (ok, non-finite, position bound, roll bound, with the first failing step).
"""
from __future__ import annotations

import enum
import math
from typing import Any, NamedTuple

import jax.numpy as jnp

__all__ = ["TrackingErrors", "Status", "DIVERGE_POSITION", "DIVERGE_ROLL", "status_name",
           "failed",
           "state_terms", "step_status", "StatusAcc", "status_init", "status_update",
           "MetricsAcc", "metrics_init", "accumulate_state", "accumulate_input",
           "metrics_finish", "tracking_errors", "register_errors"]

#: A rollout fails when |z| or |y| of either craft exceeds DIVERGE_POSITION [m], or |phi|
#: exceeds DIVERGE_ROLL [rad] (thrust pointing sideways or down: the emulation has failed).
DIVERGE_POSITION = 1.0e4
DIVERGE_ROLL = math.pi / 2


class Status(enum.IntEnum):
    """A rollout's status code: the cause found at its first failing step."""
    OK = 0
    NON_FINITE = 1        # a state, thrust or stick command is NaN or +-inf
    POSITION_BOUND = 2    # |z| or |y| of either craft > DIVERGE_POSITION
    ROLL_BOUND = 3        # |phi| of either craft > DIVERGE_ROLL
    ESTIMATE_BOUND = 4    # an adaptation estimate held at its projection bound (adapt): a
                          # warning, not a failure (`failed`); a later failure replaces it


def status_name(code) -> str:
    return Status(int(code)).name.lower().replace("_", "-")


class TrackingErrors(NamedTuple):
    """Emulation errors helicopter - spacecraft and the guidance error z_s - z_d (docs/model.md section
    7), max-abs and RMS over the valid state samples; the means used by the tuning loss; input
    statistics over the valid input steps; the rollout's status."""
    max_ez: Any             # [m]
    rms_ez: Any
    max_ephi: Any           # [rad]
    rms_ephi: Any
    max_ey: Any             # [m]
    rms_ey: Any
    max_guidance: Any       # [m]
    rms_guidance: Any
    mse_ez: Any             # mean of e_z^2 [m^2]
    mse_ephi: Any           # [rad^2]
    mse_ey: Any             # [m^2]
    mse_stick_rate: Any     # mean of both sticks' squared rates [(rad/s)^2]
    mse_excess: Any         # mean squared stick excess beyond its limit [rad^2]
    saturated_fraction: Any  # fraction of input steps with a clipped stick
    min_thrust: Any         # smallest thrust [N]
    max_roll_h: Any         # largest |phi_h| [rad] (the helicopter's roll range)
    final_spacecraft: Any   # the spacecraft's state at the last valid sample (t = tf)
    status: Any             # Status code (int32)
    first_failure: Any      # first failing step (state sample index), -1 if none
    diverged: Any           # a failure status (metrics.failed: not OK, not ESTIMATE_BOUND)


_TERMS = ("ez", "ephi", "ey", "guidance", "roll_h")


def state_terms(x_s, x_h, h_d) -> dict:
    """The per-sample errors (e_z = z_h - z_s with z = -h, etc.)."""
    return {"ez": x_s.h - x_h.h, "ephi": x_h.phi - x_s.phi, "ey": x_h.y - x_s.y,
            "guidance": h_d - x_s.h, "roll_h": x_h.phi}


def _rate_sq(s, s_prev, dt):
    return ((s - s_prev) / dt) ** 2


def step_status(x_s, x_h, valid, inputs=(), valid_input=False, estimate_bound=None):
    """Status code of one step: the state sample (if `valid`) and the commands formed from it
    (thrusts, sticks, stick excess; if `valid_input`), and the adaptation's bound flag.
    Non-finite wins over the position bound, over the roll bound, over the estimate bound."""
    fin = jnp.all(jnp.stack([jnp.isfinite(a) for a in (*x_s, *x_h)]), axis=0)
    if inputs:
        fin_in = jnp.all(jnp.stack([jnp.isfinite(a) for a in inputs]), axis=0)
        fin = fin & (fin_in | ~valid_input)
    pos = jnp.maximum(jnp.maximum(jnp.abs(x_s.h), jnp.abs(x_h.h)),
                      jnp.maximum(jnp.abs(x_s.y), jnp.abs(x_h.y)))
    roll = jnp.maximum(jnp.abs(x_s.phi), jnp.abs(x_h.phi))
    code = jnp.where(~fin, int(Status.NON_FINITE),
                     jnp.where(pos > DIVERGE_POSITION, int(Status.POSITION_BOUND),
                               jnp.where(roll > DIVERGE_ROLL, int(Status.ROLL_BOUND), 0)))
    if estimate_bound is not None:
        code = jnp.where((code == 0) & estimate_bound & valid_input,
                         int(Status.ESTIMATE_BOUND), code)
    return jnp.where(valid, code, 0).astype(jnp.int32)       # valid_input implies valid


class StatusAcc(NamedTuple):
    code: Any
    first: Any


def status_init() -> StatusAcc:
    return StatusAcc(jnp.zeros((), jnp.int32), jnp.full((), -1, jnp.int32))


def failed(code):
    """A status code that is a failure (diverged): every code but OK and ESTIMATE_BOUND (an
    estimate held at its projection bound is reported, the rollout itself is sound)."""
    return (code != 0) & (code != int(Status.ESTIMATE_BOUND))


def status_update(acc: StatusAcc, code, k) -> StatusAcc:
    """The first failure's code and step; an ESTIMATE_BOUND is kept only until a failure."""
    bound = int(Status.ESTIMATE_BOUND)
    new = ((acc.code == 0) & (code != 0)) | ((acc.code == bound) & failed(code))
    return StatusAcc(jnp.where(new, code, acc.code), jnp.where(new, k, acc.first).astype(jnp.int32))


class MetricsAcc(NamedTuple):
    """Running reductions: maxima and sums of squares of the state terms, input sums."""
    max: dict
    sumsq: dict
    n_state: Any
    rate_sq: Any
    excess_sq: Any
    n_sat: Any
    n_input: Any
    min_thrust: Any
    prev_sticks: Any      # (coll, roll) of the previous step
    started: Any          # False before step 0 (then s_{-1} = s_0)
    last_x_s: Any         # the spacecraft state at the last valid sample so far


def metrics_init(dtype) -> MetricsAcc:
    from ..plants.spacecraft import SpacecraftState
    z = jnp.zeros((), dtype)
    i = jnp.zeros((), jnp.int32)
    return MetricsAcc({k: z for k in _TERMS}, {k: z for k in _TERMS}, i, z, z, i, i,
                      jnp.full((), jnp.inf, dtype), (z, z), jnp.zeros((), bool),
                      SpacecraftState(z, z, z, z, z, z))


def accumulate_state(acc: MetricsAcc, x_s, x_h, h_d, valid) -> MetricsAcc:
    terms = state_terms(x_s, x_h, h_d)
    mx = {k: jnp.where(valid, jnp.maximum(acc.max[k], jnp.abs(e)), acc.max[k])
          for k, e in terms.items()}
    sq = {k: jnp.where(valid, acc.sumsq[k] + e**2, acc.sumsq[k]) for k, e in terms.items()}
    last = type(x_s)(*(jnp.where(valid, a, b) for a, b in zip(x_s, acc.last_x_s)))
    return acc._replace(max=mx, sumsq=sq, n_state=acc.n_state + valid, last_x_s=last)


def accumulate_input(acc: MetricsAcc, coll, roll, excess, saturated, f1, f2, valid,
                     dt) -> MetricsAcc:
    c0, r0 = (jnp.where(acc.started, p, s) for p, s in zip(acc.prev_sticks, (coll, roll)))
    rate = _rate_sq(coll, c0, dt) + _rate_sq(roll, r0, dt)
    add = lambda old, v: jnp.where(valid, old + v, old)
    return acc._replace(
        rate_sq=add(acc.rate_sq, rate), excess_sq=add(acc.excess_sq, excess**2),
        n_sat=add(acc.n_sat, saturated.astype(jnp.int32)), n_input=acc.n_input + valid,
        min_thrust=jnp.where(valid, jnp.minimum(acc.min_thrust, jnp.minimum(f1, f2)),
                             acc.min_thrust),
        prev_sticks=(coll, roll), started=jnp.ones_like(acc.started))


def metrics_finish(acc: MetricsAcc, status: StatusAcc) -> TrackingErrors:
    dtype = acc.min_thrust.dtype
    c = acc.n_state.astype(dtype)
    mse = {k: acc.sumsq[k] / c for k in _TERMS}
    ni = jnp.maximum(acc.n_input, 1).astype(dtype)
    return TrackingErrors(
        acc.max["ez"], jnp.sqrt(mse["ez"]), acc.max["ephi"], jnp.sqrt(mse["ephi"]),
        acc.max["ey"], jnp.sqrt(mse["ey"]), acc.max["guidance"], jnp.sqrt(mse["guidance"]),
        mse["ez"], mse["ephi"], mse["ey"], acc.rate_sq / ni, acc.excess_sq / ni,
        acc.n_sat.astype(dtype) / ni, acc.min_thrust, acc.max["roll_h"], acc.last_x_s,
        status.code, status.first, failed(status.code))


#: Rollout types of other plant pairs and their metrics (`register_errors`).
ERRORS_OF: dict = {}


def register_errors(rollout_type: type, fn) -> None:
    """`tracking_errors` of a `rollout_type` (e.g. the 3-D `Rollout3D`) is `fn(rollout)`."""
    ERRORS_OF[rollout_type] = fn


def tracking_errors(rollout) -> TrackingErrors:
    """`TrackingErrors` of a stored `Rollout` (batched too: the last axis is time), with the
    same terms and masks as the in-scan metrics. Status and first failing step are the
    rollout's own (checked in the scan). Another pair's rollout type gets its registered
    metrics (`register_errors`: a `Rollout3D` its `TrackingErrors3D`)."""
    if type(rollout) in ERRORS_OF:
        return ERRORS_OF[type(rollout)](rollout)
    r = rollout
    m, mi = r.valid, r.valid_input
    terms = state_terms(r.spacecraft, r.helicopter, -r.z_d)
    cnt = jnp.sum(m, axis=-1).astype(r.t.dtype)
    mx = {k: jnp.max(jnp.where(m, jnp.abs(e), 0.0), axis=-1) for k, e in terms.items()}
    mse = {k: jnp.sum(jnp.where(m, e**2, 0.0), axis=-1) / cnt for k, e in terms.items()}
    dt = r.t[..., 1] - r.t[..., 0]
    prev = lambda s: jnp.concatenate([s[..., :1], s[..., :-1]], axis=-1)
    rate = (_rate_sq(r.delta_coll, prev(r.delta_coll), dt[..., None])
            + _rate_sq(r.delta_roll, prev(r.delta_roll), dt[..., None]))
    ni = jnp.maximum(jnp.sum(mi, axis=-1), 1).astype(r.t.dtype)
    mean_in = lambda v: jnp.sum(jnp.where(mi, v, 0.0), axis=-1) / ni
    min_thrust = jnp.min(jnp.where(mi, jnp.minimum(r.f1, r.f2), jnp.inf), axis=-1)
    last = jnp.sum(m, axis=-1, keepdims=True) - 1
    final = type(r.spacecraft)(*(jnp.take_along_axis(a, last, axis=-1)[..., 0]
                                 for a in r.spacecraft))
    return TrackingErrors(
        mx["ez"], jnp.sqrt(mse["ez"]), mx["ephi"], jnp.sqrt(mse["ephi"]), mx["ey"],
        jnp.sqrt(mse["ey"]), mx["guidance"], jnp.sqrt(mse["guidance"]), mse["ez"], mse["ephi"],
        mse["ey"], mean_in(rate), mean_in(r.stick_excess**2),
        jnp.sum(mi & r.saturated, axis=-1) / ni, min_thrust, mx["roll_h"], final, r.status,
        r.first_failure, failed(r.status))
