"""What a three-dimensional rollout keeps (docs/model.md section 14): the 3-D observers beside
the planar ones (`jaxemu.engine.observers`), with the same protocol.

    SaveRollout3D()   the full `Rollout3D`, or with every=k each k-th step
    SaveMetrics3D()   `TrackingErrors3D` only, accumulated in the scan

`simulate` maps the planar observer a user passes (`SaveRollout()`, `SaveMetrics()`,
`SaveEvery(k)`) to these for a 3-D scenario (`observer_3d`).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core.components import component, static
from .loop3d import FinalSample3D, StepRecord3D
from .metrics import failed, register_errors
from .metrics3d import (accumulate_input_3d, accumulate_state_3d, metrics_finish_3d,
                        metrics_init_3d, tracking_errors_3d)
from .observers import SaveMetrics, SaveRollout, check_observer

__all__ = ["Rollout3D", "SaveRollout3D", "SaveMetrics3D", "observer_3d"]

_COORDS = ("x", "y", "z", "phi", "theta", "psi")
_STICKS = ("coll", "roll", "pitch", "yaw")


class Rollout3D(NamedTuple):
    """One 3-D closed-loop run (section 14's outputs): states at t_0..t_n, inputs at
    t_0..t_{n-1}; positions [m] NED, angles [rad], thrusts [N], yaw torque [N m], sticks
    [rad]."""
    t: Any
    x_s: Any
    y_s: Any
    z_s: Any
    phi_s: Any
    theta_s: Any
    psi_s: Any
    x_h: Any
    y_h: Any
    z_h: Any
    phi_h: Any
    theta_h: Any
    psi_h: Any
    z_d: Any              # desired z, roll and pitch (section 14's trajectory)
    phi_d: Any
    theta_d: Any
    f1: Any
    f2: Any
    f3: Any
    f4: Any
    n_yaw: Any
    delta_coll: Any       # applied (clipped) sticks
    delta_roll: Any
    delta_pitch: Any
    delta_yaw: Any
    delta_collref: Any    # reference sticks of the inversion
    delta_rollref: Any
    delta_pitchref: Any
    delta_yawref: Any
    delta_coll_newref: Any    # with the D terms
    delta_roll_newref: Any
    delta_pitch_newref: Any
    delta_yaw_newref: Any
    delta_coll_emu: Any       # Eq. 10's signals
    delta_roll_emu: Any
    delta_pitch_emu: Any
    delta_yaw_emu: Any
    saturated: Any
    stick_excess: Any
    valid: Any
    valid_input: Any
    diverged: Any
    status: Any
    first_failure: Any
    spacecraft: Any       # full SpacecraftState3D (n + 1 samples)
    helicopter: Any       # full HelicopterState3D


def _emit(rec: StepRecord3D):
    return rec.x_s, rec.x_h, rec.thrust, rec.sticks


def _to_rollout(ys, final, status, loop, every: int, n: int) -> Rollout3D:
    x_s, x_h, thrust, eo = ys
    k_in = jnp.arange(thrust[0].shape[0]) * every
    k_st = k_in
    if final is not None:
        x_s, x_h = jax.tree_util.tree_map(
            lambda a, b: jnp.concatenate([a, jnp.asarray(b)[None]]), (x_s, x_h),
            (final.x_s, final.x_h))
        k_st = jnp.concatenate([k_in, jnp.asarray([n])])
    t = loop.times(k_st)
    z_d, phi_d, theta_d = loop.desired_at(t, x_s)
    kw = {f"{c}_s": getattr(x_s, c) for c in _COORDS}
    kw.update({f"{c}_h": getattr(x_h, c) for c in _COORDS})
    kw.update(dict(zip(("f1", "f2", "f3", "f4", "n_yaw"), thrust)))
    for suffix, vals in (("", eo.sticks), ("ref", eo.refs), ("_newref", eo.newrefs),
                         ("_emu", eo.emus)):
        kw.update({f"delta_{c}{suffix}": v for c, v in zip(_STICKS, vals)})
    return Rollout3D(t=t, z_d=z_d, phi_d=phi_d, theta_d=theta_d, saturated=eo.saturated,
                     stick_excess=eo.excess, valid=loop.valid_state(k_st),
                     valid_input=loop.valid_input(k_in), diverged=failed(status.code),
                     status=status.code, first_failure=status.first, spacecraft=x_s,
                     helicopter=x_h, **kw)


@component
class SaveRollout3D:
    """Keep the full `Rollout3D`, or each `every`-th step (as the planar `SaveRollout`)."""

    every: int = static(1)

    @property
    def stride(self) -> int:
        return self.every

    def init(self, dtype):
        return ()

    def update(self, acc, rec):
        return acc

    def emit(self, rec):
        return _emit(rec)

    def finish(self, acc, ys, final: FinalSample3D, status, n: int, loop) -> Rollout3D:
        return _to_rollout(ys, final if n % self.every == 0 else None, status, loop,
                           self.every, n)


@component
class SaveMetrics3D:
    """Keep `TrackingErrors3D` only, accumulated inside the scan."""

    dt: float = static(0.01)
    stride = 1

    def init(self, dtype):
        from ..plants.spacecraft3d import SpacecraftState3D
        return metrics_init_3d(dtype, SpacecraftState3D(*(0.0,) * 12))

    def update(self, acc, rec: StepRecord3D):
        acc = accumulate_state_3d(acc, rec.x_s, rec.x_h, rec.z_d, rec.valid)
        return accumulate_input_3d(acc, rec.sticks, rec.thrust, rec.valid_input, self.dt)

    def emit(self, rec):
        return None

    def finish(self, acc, ys, final: FinalSample3D, status, n: int, loop):
        acc = accumulate_state_3d(acc, final.x_s, final.x_h, final.z_d, final.valid)
        return metrics_finish_3d(acc, status)


def observer_3d(observer, dt: float):
    """The 3-D observer for what a user passed (None, a planar or a 3-D one)."""
    if isinstance(observer, (SaveRollout3D, SaveMetrics3D)):
        return SaveMetrics3D(dt=dt) if isinstance(observer, SaveMetrics3D) else observer
    observer = check_observer(observer, dt)
    if isinstance(observer, SaveMetrics):
        return SaveMetrics3D(dt=dt)
    assert isinstance(observer, SaveRollout)
    return SaveRollout3D(every=observer.every)


register_errors(Rollout3D, tracking_errors_3d)
