"""What a rollout keeps: observers of the closed-loop scan, in the spirit of diffrax's `SaveAt`.

    SaveRollout()   the full `Rollout` (states at t_0..t_n, inputs at t_0..t_{n-1})
    SaveMetrics()   `TrackingErrors` only, accumulated inside the scan: memory independent of
                    the horizon (with `checkpoint`, a gradient's too, but for one carry a segment)
    SaveEvery(k)    a `Rollout` of every k-th step: states and inputs at t_0, t_k, ... before
                    t_n, and the final state t_n when k divides n

An observer is a static component: `init(dtype) -> acc`, `update(acc, record) -> acc` every
step, `emit(record)` stacked by the scan every `stride` steps, and `finish(acc, ys, final,
status, n, loop)`. The engine (`jaxemu.engine.loop`) runs the failure check for every observer.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core.components import component, static
from ..emulation.emulator import EmulatorOutput
from ..plants.helicopter import HelicopterState
from .metrics import (MetricsAcc, StatusAcc, failed, accumulate_input, accumulate_state,
                      metrics_finish, metrics_init)
from ..core.options import check_positive_int
from ..plants.spacecraft import SpacecraftState

__all__ = ["Rollout", "StepRecord", "FinalSample", "SaveRollout", "SaveMetrics", "SaveEvery",
           "check_observer"]


class StepRecord(NamedTuple):
    """Everything of step k (states at t_k, before the step)."""
    k: Any
    t: Any                       # t_k [s]
    x_s: SpacecraftState
    x_h: HelicopterState         # true state (not the noisy measurement)
    f1: Any                      # clipped thrusts [N]
    f2: Any
    sticks: EmulatorOutput       # applied sticks, references, Eq. 10/15/16 signals
    h_d: Any                     # desired altitude at t_k [m] (= h_s without a desired one)
    phi_d: Any                   # desired roll [rad]
    valid: Any                   # k <= round(tf/dt)
    valid_input: Any             # k + 1 <= round(tf/dt)


class FinalSample(NamedTuple):
    """The state sample t_n after the last step."""
    t: Any
    x_s: SpacecraftState
    x_h: HelicopterState
    h_d: Any
    phi_d: Any
    valid: Any


class Rollout(NamedTuple):
    """One closed-loop run. States at t_0..t_n (n + 1 samples), inputs at t_0..t_{n-1}."""
    t: Any                  # [s], t_k = k dt
    z_s: Any                # spacecraft z [m], positive down
    phi_s: Any              # spacecraft roll [rad]
    y_s: Any                # spacecraft lateral position [m]
    z_h: Any                # helicopter z [m]
    phi_h: Any
    y_h: Any
    z_d: Any                # desired z [m] (Eq. 1)
    phi_d: Any              # desired roll [rad] (Eq. 2)
    f1: Any                 # clipped thrusts [N] (n samples)
    f2: Any
    delta_coll: Any         # applied (clipped) sticks [rad]
    delta_roll: Any
    delta_collref: Any      # reference sticks from the inversion [rad]
    delta_rollref: Any
    delta_coll_newref: Any  # Eq. 15, 16
    delta_roll_newref: Any
    delta_coll_emu: Any     # Eq. 10 emulator commands (scaled as the mode says)
    delta_roll_emu: Any
    saturated: Any          # a stick was clipped at this step (n samples)
    stick_excess: Any       # |command - applied| of both sticks [rad] (n), for soft penalties
    valid: Any              # state sample belongs to this trajectory's own [0, tf] (n + 1)
    diverged: Any           # a failure status (metrics.failed: not OK, not ESTIMATE_BOUND)
    spacecraft: SpacecraftState  # full states (n + 1 samples)
    helicopter: HelicopterState
    valid_input: Any = None      # input step k acts inside [0, tf]: k + 1 <= round(tf/dt) (n)
    status: Any = None           # metrics.Status code of the first failure (0: ok)
    first_failure: Any = None    # its step (state sample index), -1 if none


def _emit(rec: StepRecord):
    return (rec.x_s, rec.x_h, rec.f1, rec.f2, rec.sticks)


def _append(seq, last):
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, jnp.asarray(b)[None]]),
                                  seq, last)


def _to_rollout(ys, final: FinalSample | None, status: StatusAcc, loop, every: int,
                n: int) -> Rollout:
    """The Rollout of the emitted steps 0, every, 2 every, ... (and t_n); times, desired
    trajectory and masks are the loop's own (`ClosedLoop.times`, `desired_at`, `valid_*`)."""
    x_s, x_h, f1, f2, eo = ys
    k_in = jnp.arange(f1.shape[0]) * every
    if final is not None:
        x_s, x_h = _append((x_s, x_h), (final.x_s, final.x_h))
        k_st = jnp.concatenate([k_in, jnp.asarray([n])])
    else:
        k_st = k_in
    t = loop.times(k_st)
    h_d, phi_d = loop.desired_at(t, x_s)
    return Rollout(
        t=t, z_s=-x_s.h, phi_s=x_s.phi, y_s=x_s.y, z_h=-x_h.h, phi_h=x_h.phi, y_h=x_h.y,
        z_d=-h_d, phi_d=phi_d, f1=f1, f2=f2, delta_coll=eo.coll, delta_roll=eo.roll,
        delta_collref=eo.coll_ref, delta_rollref=eo.roll_ref,
        delta_coll_newref=eo.coll_newref, delta_roll_newref=eo.roll_newref,
        delta_coll_emu=eo.coll_emu, delta_roll_emu=eo.roll_emu, saturated=eo.saturated,
        stick_excess=eo.excess, valid=loop.valid_state(k_st), diverged=failed(status.code),
        spacecraft=x_s, helicopter=x_h, valid_input=loop.valid_input(k_in),
        status=status.code, first_failure=status.first)


@component
class SaveRollout:
    """Keep the full `Rollout`, or with `every = k` (`SaveEvery(k)`) every k-th step: states
    and inputs at t_0, t_k, t_2k, ... before t_n, and the final state t_n when k divides n.
    The status is always the full rollout's; `tracking_errors` of a subsampled rollout reduces
    over the kept samples only."""

    every: int = static(1)

    @property
    def stride(self) -> int:
        return self.every

    def init(self, dtype):
        return ()

    def update(self, acc, rec: StepRecord):
        return acc

    def emit(self, rec: StepRecord):
        return _emit(rec)

    def finish(self, acc, ys, final: FinalSample, status: StatusAcc, n: int, loop) -> Rollout:
        return _to_rollout(ys, final if n % self.every == 0 else None, status, loop,
                           self.every, n)


def SaveEvery(every: int) -> SaveRollout:
    """Keep every `every`-th step (see `SaveRollout`)."""
    return SaveRollout(every=every)


@component
class SaveMetrics:
    """Keep `TrackingErrors` only, accumulated inside the scan (`jaxemu.engine.metrics`)."""

    dt: float = static(0.01)
    stride = 1

    def init(self, dtype) -> MetricsAcc:
        return metrics_init(dtype)

    def update(self, acc: MetricsAcc, rec: StepRecord) -> MetricsAcc:
        acc = accumulate_state(acc, rec.x_s, rec.x_h, rec.h_d, rec.valid)
        eo = rec.sticks
        return accumulate_input(acc, eo.coll, eo.roll, eo.excess, eo.saturated, rec.f1, rec.f2,
                                rec.valid_input, self.dt)

    def emit(self, rec: StepRecord):
        return None

    def finish(self, acc, ys, final: FinalSample, status: StatusAcc, n: int, loop):
        acc = accumulate_state(acc, final.x_s, final.x_h, final.h_d, final.valid)
        return metrics_finish(acc, status)


def check_observer(observer, dt: float):
    """The observer to use (default SaveRollout); SaveMetrics gets the rollout's dt."""
    if observer is None:
        return SaveRollout()
    if isinstance(observer, SaveMetrics):
        return SaveMetrics(dt=dt)
    if isinstance(observer, SaveRollout):
        check_positive_int("SaveEvery.every", observer.every)
        return observer
    raise TypeError(f"observer must be SaveRollout(), SaveMetrics() or SaveEvery(k), got "
                    f"{type(observer).__name__}")
