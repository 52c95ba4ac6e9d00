"""The rollout engine: one scan over the composed step of the closed loop (docs/model.md section 6)

    controller -> thruster limits -> stick law (references, Eq. 10-16, PID) -> both plants

with the disturbance feeding gusts, sensor noise and (`PlantDrift`) the helicopter's drifting
constants, and an observer deciding what is kept
(`jaxemu.engine.observers`). `ClosedLoop` is a pytree: its numbers are leaves and its structure
(components' configuration, dt) is static, so new numbers never recompile.

Order at step k: read both states; the controller gives the thrusts at t_k (clipped); the
disturbance gives the wind and the sensor noise of step k; the stick law forms the sticks from
the spacecraft state, the thrusts and the measured helicopter state; then both plants advance
over [t_k, t_k + dt] with their inputs held, and every component's state is updated.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core.components import component, static
from ..control.controller import LoopPoint, closed_loop_field
from ..plants.disturbance import NoDisturbance
from ..plants.helicopter import HelicopterState
from ..plants.pair import PlanarPair
from .metrics import status_init, status_update, step_status
from .observers import FinalSample, SaveRollout, StepRecord
from ..core.params import Params
from ..plants.spacecraft import SpacecraftState
from ..emulation.layer import EmulationLayer, LayerInput

__all__ = ["ClosedLoop", "LoopBase", "LoopState", "rollout", "segmented_scan"]


class LoopState(NamedTuple):
    """The state of every component of the loop."""
    spacecraft: SpacecraftState
    helicopter: HelicopterState
    emulator: Any          # the stick law's state (EmulatorState)
    controller: Any = ()   # the controller's (any pytree)
    disturbance: Any = ()  # the disturbance's


class LoopBase:
    """What the loops of every plant pair share (`ClosedLoop`, the 3-D `SpatialLoop`): the
    initial state of every component, the step times and the validity masks. Fields used:
    controller, stick_law, x_s0, n_own, disturbance, dh0, dphi0, plants, dt."""

    def init(self, params: Params, key=None) -> "LoopState":
        x_s = self.x_s0
        x_h = self.plants.init_helicopter(x_s, self.dh0, self.dphi0, params)
        dist = self.disturbance.init(key, params) if self.disturbance.needs_key else ()
        return LoopState(x_s, x_h, self.stick_law.init(x_s, x_h, params),
                         self.controller.init(x_s, params), dist)

    def times(self, k):
        """t_k = k dt [s] (docs/model.md section 6)."""
        return jnp.asarray(k).astype(jnp.result_type(float)) * self.dt

    def valid_state(self, k):
        """State sample k belongs to the landing: k <= round(tf/dt)."""
        return k <= self.n_own

    def valid_input(self, k):
        """Input step k acts over [t_k, t_k+1] inside the landing: k + 1 <= round(tf/dt)."""
        return k + 1 <= self.n_own


@component
class ClosedLoop(LoopBase):
    """One landing: the components and the initial condition.

    controller: a controller object (`jaxemu.control.controller`); stick_law: `EmulationLayer`;
    disturbance: `NoDisturbance` or `GustsAndNoise`; plants: the plant pair (`PlanarPair`);
    x_s0: the spacecraft's initial `SpacecraftState`; dh0 [m], dphi0 [rad]: the helicopter's
    initial offset from it (both otherwise at rest, theta0 = theta_hover); n_own: the
    landing's own number of steps round(tf/dt) (samples past it are not `valid`); desired:
    the desired trajectory for z_d, phi_d and the guidance error (None: no desired one);
    dt [s]: the step (static).
    """

    controller: Any
    stick_law: EmulationLayer
    x_s0: SpacecraftState
    n_own: Any
    desired: Any = None
    disturbance: Any = NoDisturbance()
    dh0: Any = 0.0
    dphi0: Any = 0.0
    plants: Any = PlanarPair()
    dt: float = static(0.01)

    def desired_at(self, t, x_s):
        """(h_d, phi_d) at t; the spacecraft's own (h, phi) when there is no desired one."""
        if self.desired is None:
            return x_s.h, x_s.phi
        return self.desired.height(t).h, self.desired.roll(t).phi

    def step(self, state: LoopState, k, params: Params):
        """(state at t_k, k) -> (state at t_k+1, StepRecord of step k)."""
        t = self.times(k)
        x_s, x_h = state.spacecraft, state.helicopter
        c_state, thrust = self.controller.step(state.controller, t, x_s, params)
        f1, f2 = self.plants.clip(thrust, params)
        d_state, d = self.disturbance.step(state.disturbance, k, params)
        meas = self.plants.measured(x_h, d)
        field = point = None
        if self.stick_law.reference == "spacecraft":
            field = closed_loop_field(self.controller, state.controller, params, self.dt)
            point = LoopPoint(x_s, state.controller)
        e_state, out = self.stick_law.step(
            state.emulator, LayerInput(t, x_s, meas, f1, f2, field, point), params)
        x_s1, x_h1 = self.plants.advance(x_s, x_h, (f1, f2), (out.coll, out.roll), d, params)
        h_d, phi_d = self.desired_at(t, x_s)
        rec = StepRecord(k, t, x_s, x_h, f1, f2, out, h_d, phi_d, self.valid_state(k),
                         self.valid_input(k))
        return LoopState(x_s1, x_h1, e_state, c_state, d_state), rec

    def step_code(self, rec: StepRecord):
        """The failure check of step k (`metrics.step_status`): states, thrusts, sticks."""
        eo = rec.sticks
        return step_status(rec.x_s, rec.x_h, rec.valid,
                           (rec.f1, rec.f2, eo.coll, eo.roll, eo.excess), rec.valid_input,
                           eo.estimate_bound)

    def final_code(self, final: FinalSample):
        return step_status(final.x_s, final.x_h, final.valid)

    def final(self, state: LoopState, n: int) -> FinalSample:
        t = self.times(n)
        h_d, phi_d = self.desired_at(t, state.spacecraft)
        return FinalSample(t, state.spacecraft, state.helicopter, h_d, phi_d,
                           self.valid_state(n))


def segmented_scan(body, carry, n: int, segment: int | None):
    """lax.scan of `body(carry, None)` for n steps, or with `segment`: over rematerialised
    segments of that many steps (`jax.checkpoint`), so a gradient stores one carry per segment
    and recomputes inside. Nothing but the carry is scanned over (no per-step input array)."""
    if segment is None or segment >= n:
        return jax.lax.scan(body, carry, None, length=n)
    nb, rest = divmod(n, segment)

    @jax.checkpoint
    def seg(c, _):
        return jax.lax.scan(body, c, None, length=segment)

    carry, ys = jax.lax.scan(seg, carry, None, length=nb)
    ys = jax.tree_util.tree_map(lambda a: a.reshape((nb * segment,) + a.shape[2:]), ys)
    if rest:
        carry, ys_tail = jax.lax.scan(body, carry, None, length=rest)
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, ys_tail)
    return carry, ys


def rollout(loop: ClosedLoop, params: Params, n: int, *, key=None, observer=None,
            checkpoint: int | None = None):
    """Run `loop` for `n` steps (static) and return what `observer` keeps (default: the full
    `Rollout`). Traceable: jit, vmap and grad go through it. `key` feeds the disturbance;
    `checkpoint` rematerialises the scan in segments of that many steps (or strides). The
    step index is carried, so memory does not grow with n unless the observer keeps samples."""
    observer = SaveRollout() if observer is None else observer
    dtype = jnp.result_type(float)
    state0 = loop.init(params, key)

    def one(carry):
        state, status, acc, k = carry
        state1, rec = loop.step(state, k, params)
        code = loop.step_code(rec)
        return (state1, status_update(status, code, k), observer.update(acc, rec), k + 1), rec

    def quiet(c, length):
        """`length` steps that emit nothing."""
        if length <= 0:
            return c
        return jax.lax.scan(lambda cc, _: (one(cc)[0], None), c, None, length=length)[0]

    stride = observer.stride

    def block(c, _):
        c, rec = one(c)
        return quiet(c, stride - 1), observer.emit(rec)

    nblocks, rest = divmod(n, stride)
    carry0 = (state0, status_init(), observer.init(dtype), jnp.zeros((), jnp.int32))
    carry, ys = segmented_scan(block, carry0, nblocks, checkpoint)
    if rest:                      # a last, shorter block (SaveEvery with k not dividing n)
        carry, rec = one(carry)
        carry = quiet(carry, rest - 1)
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), ys,
                                    observer.emit(rec))
    last, status, acc, _ = carry
    final = loop.final(last, n)
    status = status_update(status, loop.final_code(final), n)
    return observer.finish(acc, ys, final, status, n, loop)
