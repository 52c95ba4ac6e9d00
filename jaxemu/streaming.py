"""Rollouts reduced to error metrics on the fly: nothing of the trajectory is kept, so memory
does not grow with the horizon (with `checkpoint`, neither does a gradient's, beyond one carry
per segment). Used by Monte-Carlo and for long-horizon gradients.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from .emulator import Gains
from .params import Params
from .simulate import Prepared, _scan, is_diverged, prepare_rollout, run_closed_loop
from .trajectory import Trajectory

__all__ = ["ErrorStats", "StreamedErrors", "run_streaming", "streaming_errors"]


class ErrorStats(NamedTuple):
    """Running maxima and sums of squares over the valid state samples, saturation counts and
    the smallest thrust over the valid input steps."""
    max_ez: Any
    sum_ez: Any
    max_ephi: Any
    sum_ephi: Any
    max_ey: Any
    sum_ey: Any
    max_g: Any
    sum_g: Any
    count: Any
    sat: Any
    steps: Any
    min_thrust: Any
    diverged: Any


class StreamedErrors(NamedTuple):
    """SPEC section 7's errors (as `tracking_errors`) plus the means of squares used by losses,
    the fraction of steps with a saturated stick, the smallest thrust and the diverged flag."""
    max_ez: Any
    rms_ez: Any
    max_ephi: Any
    rms_ephi: Any
    max_ey: Any
    rms_ey: Any
    max_guidance: Any
    rms_guidance: Any
    mse_ez: Any
    mse_ephi: Any
    saturated_fraction: Any
    min_thrust: Any
    diverged: Any


def _init(dtype) -> ErrorStats:
    z = jnp.zeros((), dtype)
    i = jnp.zeros((), jnp.int32)
    return ErrorStats(z, z, z, z, z, z, z, z, i, i, i, jnp.full((), jnp.inf, dtype),
                      jnp.zeros((), bool))


def _add_state(st: ErrorStats, x_s, x_h, h_d, v) -> ErrorStats:
    ez, ephi, ey, g = x_s.h - x_h.h, x_h.phi - x_s.phi, x_h.y - x_s.y, h_d - x_s.h
    m = lambda old, e: jnp.where(v, jnp.maximum(old, jnp.abs(e)), old)
    s = lambda old, e: jnp.where(v, old + e**2, old)
    return st._replace(max_ez=m(st.max_ez, ez), sum_ez=s(st.sum_ez, ez),
                       max_ephi=m(st.max_ephi, ephi), sum_ephi=s(st.sum_ephi, ephi),
                       max_ey=m(st.max_ey, ey), sum_ey=s(st.sum_ey, ey),
                       max_g=m(st.max_g, g), sum_g=s(st.sum_g, g), count=st.count + v,
                       diverged=st.diverged | (v & is_diverged(x_s, x_h)))


def _finish(st: ErrorStats) -> StreamedErrors:
    c = st.count
    return StreamedErrors(
        st.max_ez, jnp.sqrt(st.sum_ez / c), st.max_ephi, jnp.sqrt(st.sum_ephi / c), st.max_ey,
        jnp.sqrt(st.sum_ey / c), st.max_g, jnp.sqrt(st.sum_g / c), st.sum_ez / c,
        st.sum_ephi / c, st.sat / jnp.maximum(st.steps, 1), st.min_thrust, st.diverged)


def run_streaming(prep: Prepared, n: int, *, disturbance: Callable | None = None, dstate0=None,
                  checkpoint: int | None = None) -> StreamedErrors:
    """Scan the prepared closed loop for `n` steps, accumulating `ErrorStats`.

    `disturbance(dstate, k) -> (dstate_next, Disturbance)` feeds per-step gusts and sensor
    noise (Monte-Carlo); None runs SPEC's undisturbed model.
    """
    t_all, valid, desired, xs, carry0, step = prep

    def body(carry, inp):
        loop, dstate, st = carry
        k, x = inp
        if disturbance is not None:
            dstate, d = disturbance(dstate, k)
            x = x._replace(disturbance=d)
        loop_next, (x_s, x_h, sc, eo, _, _) = step(loop, x)
        st = _add_state(st, x_s, x_h, desired.height(x.t).h, valid[k])
        vk = valid[k + 1]           # input k acts over [t_k, t_k+1]: inside this trajectory
        st = st._replace(sat=st.sat + (vk & eo.saturated), steps=st.steps + vk,
                         min_thrust=jnp.where(vk, jnp.minimum(st.min_thrust,
                                                              jnp.minimum(sc.f1, sc.f2)),
                                              st.min_thrust))
        return (loop_next, dstate, st), None

    carry = (carry0, dstate0, _init(t_all.dtype))
    (last, _, st), _ = _scan(body, carry, (jnp.arange(n), xs), n, checkpoint)
    st = _add_state(st, last.spacecraft, last.helicopter, desired.height(t_all[-1]).h,
                    valid[-1])
    return _finish(st)


_STATIC = ("controller", "dt", "n", "mode", "saturate", "inversion", "checkpoint", "reference")


def _streaming_one(traj, gains, params, model, controller, *, dt, n, mode, saturate, inversion,
                   checkpoint, reference):
    prep = prepare_rollout(traj, gains, params, model, controller, dt=dt, n=n, mode=mode,
                           saturate=saturate, inversion=inversion, reference=reference)
    return run_streaming(prep, n, checkpoint=checkpoint)


_streaming_jit = jax.jit(_streaming_one, static_argnames=_STATIC)


def streaming_errors(traj: Trajectory, gains: Gains, params: Params, *, dt: float = 0.01,
                     mode: str = "paper", saturate: bool = True, inversion: str = "linear",
                     controller: Callable | None = None, model: Params | None = None,
                     n_steps: int | None = None, checkpoint: int | None = None,
                     reference: str = "desired") -> StreamedErrors:
    """`simulate` followed by `tracking_errors`, without keeping the trajectory: same
    arguments as `simulate`, differentiable, vmap-able; with `checkpoint` the memory of a
    gradient is one carry per segment plus one segment's residuals."""
    return run_closed_loop(_streaming_jit, traj, gains, params, dt=dt, mode=mode,
                           saturate=saturate, inversion=inversion, controller=controller,
                           model=model, n_steps=n_steps, checkpoint=checkpoint,
                           reference=reference)
