"""Tracking metrics and the failure check in three dimensions (docs/model.md sections 7 and 14),
each defined once, as the planar ones (`jaxemu.engine.metrics`):

    state samples t_0..t_n, mask `valid`:
        e_x = x_h - x_s, e_y, e_z = z_h - z_s, e_phi = phi_h - phi_s, e_theta, e_psi,
        the horizontal error sqrt(e_x^2 + e_y^2), guidance z_s - z_d, the helicopter's roll
        and pitch -> max |.| and mean of squares
    input steps t_0..t_{n-1}, mask `valid_input`:
        the four sticks' squared rates, stick excess^2, saturated fraction, smallest thrust

`accumulate_3d` runs inside the scan (`SaveMetrics3D`), `tracking_errors_3d` on a stored
`Rollout3D`; both use `state_terms_3d` and the same masks. The failure check: non-finite, a
position beyond DIVERGE_POSITION on any axis, roll or pitch beyond DIVERGE_ROLL (pi/2).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from .metrics import DIVERGE_POSITION, DIVERGE_ROLL, Status, failed

__all__ = ["TrackingErrors3D", "state_terms_3d", "step_status_3d", "MetricsAcc3D",
           "metrics_init_3d", "accumulate_state_3d", "accumulate_input_3d",
           "metrics_finish_3d", "tracking_errors_3d", "TERMS_3D"]

TERMS_3D = ("ex", "ey", "ez", "ephi", "etheta", "epsi", "ehor", "guidance", "roll_h",
            "pitch_h")


class TrackingErrors3D(NamedTuple):
    """Emulation errors helicopter - spacecraft in the six coordinates (section 14), max-abs
    and RMS over the valid state samples, the means the tuning loss uses, input statistics
    and the rollout's status."""
    max_ex: Any              # [m]
    rms_ex: Any
    max_ey: Any              # [m]
    rms_ey: Any
    max_ez: Any              # [m]
    rms_ez: Any
    max_ephi: Any            # [rad]
    rms_ephi: Any
    max_etheta: Any          # [rad]
    rms_etheta: Any
    max_epsi: Any            # [rad]
    rms_epsi: Any
    max_ehor: Any            # sqrt(e_x^2 + e_y^2) [m]
    max_guidance: Any        # |z_s - z_d| [m]
    rms_guidance: Any
    mse: Any                 # dict of every term's mean square (TERMS_3D)
    mse_stick_rate: Any      # mean of the four sticks' squared rates [(rad/s)^2]
    mse_excess: Any          # mean squared stick excess [rad^2]
    saturated_fraction: Any
    min_thrust: Any          # smallest of the four thrusts [N]
    max_roll_h: Any          # largest |phi_h| [rad]
    max_pitch_h: Any         # largest |theta_h| [rad]
    final_spacecraft: Any    # the spacecraft's state at the last valid sample (t = tf)
    status: Any
    first_failure: Any
    diverged: Any


def state_terms_3d(x_s, x_h, z_d) -> dict:
    ex, ey = x_h.x - x_s.x, x_h.y - x_s.y
    return {"ex": ex, "ey": ey, "ez": x_h.z - x_s.z, "ephi": x_h.phi - x_s.phi,
            "etheta": x_h.theta - x_s.theta, "epsi": x_h.psi - x_s.psi,
            "ehor": jnp.sqrt(ex**2 + ey**2), "guidance": x_s.z - z_d, "roll_h": x_h.phi,
            "pitch_h": x_h.theta}


def step_status_3d(x_s, x_h, valid, inputs=(), valid_input=False):
    """Status code of one step (the planar rule, every axis): non-finite, then the position
    bound, then the roll / pitch bound."""
    fin = jnp.all(jnp.stack([jnp.isfinite(a) for a in (*x_s, *x_h)]), axis=0)
    if inputs:
        fin_in = jnp.all(jnp.stack([jnp.isfinite(a) for a in inputs]), axis=0)
        fin = fin & (fin_in | ~valid_input)
    pos = jnp.max(jnp.stack([jnp.abs(c) for s in (x_s, x_h) for c in (s.x, s.y, s.z)]),
                  axis=0)
    tilt = jnp.max(jnp.stack([jnp.abs(a) for s in (x_s, x_h) for a in (s.phi, s.theta)]),
                   axis=0)
    code = jnp.where(~fin, int(Status.NON_FINITE),
                     jnp.where(pos > DIVERGE_POSITION, int(Status.POSITION_BOUND),
                               jnp.where(tilt > DIVERGE_ROLL, int(Status.ROLL_BOUND), 0)))
    return jnp.where(valid, code, 0).astype(jnp.int32)


class MetricsAcc3D(NamedTuple):
    max: dict
    sumsq: dict
    n_state: Any
    rate_sq: Any
    excess_sq: Any
    n_sat: Any
    n_input: Any
    min_thrust: Any
    prev_sticks: Any
    started: Any
    last_x_s: Any


def metrics_init_3d(dtype, x_s_like) -> MetricsAcc3D:
    z = jnp.zeros((), dtype)
    i = jnp.zeros((), jnp.int32)
    zeros = {k: z for k in TERMS_3D}
    return MetricsAcc3D(zeros, dict(zeros), i, z, z, i, i, jnp.full((), jnp.inf, dtype),
                        (z, z, z, z), jnp.zeros((), bool),
                        type(x_s_like)(*(z for _ in x_s_like)))


def accumulate_state_3d(acc: MetricsAcc3D, x_s, x_h, z_d, valid) -> MetricsAcc3D:
    terms = state_terms_3d(x_s, x_h, z_d)
    mx = {k: jnp.where(valid, jnp.maximum(acc.max[k], jnp.abs(e)), acc.max[k])
          for k, e in terms.items()}
    sq = {k: jnp.where(valid, acc.sumsq[k] + e**2, acc.sumsq[k]) for k, e in terms.items()}
    last = type(x_s)(*(jnp.where(valid, a, b) for a, b in zip(x_s, acc.last_x_s)))
    return acc._replace(max=mx, sumsq=sq, n_state=acc.n_state + valid, last_x_s=last)


def accumulate_input_3d(acc: MetricsAcc3D, out, thrust, valid, dt) -> MetricsAcc3D:
    """One input step: `out` the layer's `EmulatorOutput3D`, `thrust` (F1..F4, N)."""
    prev = tuple(jnp.where(acc.started, p, s) for p, s in zip(acc.prev_sticks, out.sticks))
    rate = sum(((s - p) / dt) ** 2 for s, p in zip(out.sticks, prev))
    add = lambda old, v: jnp.where(valid, old + v, old)
    f_min = jnp.minimum(jnp.minimum(thrust[0], thrust[1]), jnp.minimum(thrust[2], thrust[3]))
    return acc._replace(
        rate_sq=add(acc.rate_sq, rate), excess_sq=add(acc.excess_sq, out.excess**2),
        n_sat=add(acc.n_sat, out.saturated.astype(jnp.int32)), n_input=acc.n_input + valid,
        min_thrust=jnp.where(valid, jnp.minimum(acc.min_thrust, f_min), acc.min_thrust),
        prev_sticks=tuple(out.sticks), started=jnp.ones_like(acc.started))


def _errors(mx, mse, rate, excess, sat, min_thrust, final, code, first):
    r = lambda k: jnp.sqrt(mse[k])
    return TrackingErrors3D(
        mx["ex"], r("ex"), mx["ey"], r("ey"), mx["ez"], r("ez"), mx["ephi"], r("ephi"),
        mx["etheta"], r("etheta"), mx["epsi"], r("epsi"), mx["ehor"], mx["guidance"],
        r("guidance"), mse, rate, excess, sat, min_thrust, mx["roll_h"], mx["pitch_h"], final,
        code, first, failed(code))


def metrics_finish_3d(acc: MetricsAcc3D, status) -> TrackingErrors3D:
    dtype = acc.min_thrust.dtype
    c = acc.n_state.astype(dtype)
    ni = jnp.maximum(acc.n_input, 1).astype(dtype)
    mse = {k: acc.sumsq[k] / c for k in TERMS_3D}
    return _errors(acc.max, mse, acc.rate_sq / ni, acc.excess_sq / ni,
                   acc.n_sat.astype(dtype) / ni, acc.min_thrust, acc.last_x_s, status.code,
                   status.first)


def tracking_errors_3d(r) -> TrackingErrors3D:
    """`TrackingErrors3D` of a stored `Rollout3D` (batched too: the last axis is time)."""
    m, mi = r.valid, r.valid_input
    terms = state_terms_3d(r.spacecraft, r.helicopter, r.z_d)
    cnt = jnp.sum(m, axis=-1).astype(r.t.dtype)
    mx = {k: jnp.max(jnp.where(m, jnp.abs(e), 0.0), axis=-1) for k, e in terms.items()}
    mse = {k: jnp.sum(jnp.where(m, e**2, 0.0), axis=-1) / cnt for k, e in terms.items()}
    dt = (r.t[..., 1] - r.t[..., 0])[..., None]
    prev = lambda s: jnp.concatenate([s[..., :1], s[..., :-1]], axis=-1)
    sticks = (r.delta_coll, r.delta_roll, r.delta_pitch, r.delta_yaw)
    rate = sum(((s - prev(s)) / dt) ** 2 for s in sticks)
    ni = jnp.maximum(jnp.sum(mi, axis=-1), 1).astype(r.t.dtype)
    mean_in = lambda v: jnp.sum(jnp.where(mi, v, 0.0), axis=-1) / ni
    f_min = jnp.minimum(jnp.minimum(r.f1, r.f2), jnp.minimum(r.f3, r.f4))
    min_thrust = jnp.min(jnp.where(mi, f_min, jnp.inf), axis=-1)
    last = jnp.sum(m, axis=-1, keepdims=True) - 1
    final = type(r.spacecraft)(*(jnp.take_along_axis(a, last, axis=-1)[..., 0]
                                 for a in r.spacecraft))
    return _errors(mx, mse, mean_in(rate), mean_in(r.stick_excess**2),
                   jnp.sum(mi & r.saturated, axis=-1) / ni, min_thrust, final, r.status,
                   r.first_failure)
