"""The spacecraft's controller (docs/model.md sections 2 and 9): Eq. 6 built in, or a landing
algorithm under test.

The contract, either of:
  * a plain function `(t, x_s, params) -> (F1, F2)` (stateless; a new function object is a
    new static argument, so it compiles anew);
  * a pytree object with `init(x_s0, params) -> state` and
    `step(state, t, x_s, params) -> (state, (F1, F2))`; its state (any pytree) is carried in
    the rollout's scan, and its numbers are leaves: two instances of the same structure share
    one compiled program.
`x_s` is a `SpacecraftState`, `params` the plants' `Params`, `t` [s]. The thrusts [N] are
clipped to [f_min, f_max] by the rollout, like Eq. 6's.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.components import check_finite, component, is_pytree_object, static
from ..core.params import Params
from ..plants.spacecraft import SpacecraftState, clip_thrust, spacecraft_dynamics, wrench_to_thrust

__all__ = ["TrajectoryController", "FunctionController", "trajectory_controller",
           "as_controller", "closed_loop_field", "LoopPoint"]


@component
class TrajectoryController:
    """The multi-stage P controller of Eq. 6 / Figure 2 tracking `desired` (a `Trajectory` or
    `HeldTrajectory`), stateless:

        w_ref = ff dh_d/dt + k_z (h_d - h);    Z = k_w m_s (w_ref - w) + m_s g_s cos(phi)
        p_ref = ff dphi_d/dt + k_phi (phi_d - phi);  L = ixx_s k_p (p_ref - p)
    and (F1, F2) from Eq. 5 inverted, unclipped. Its gains are the plants' `params` (k_z, k_w,
    k_phi, k_p, feedforward). Also callable as `(t, x_s, params) -> (F1, F2)`.
    """

    desired: Any

    def __call__(self, t, x: SpacecraftState, params: Params):
        hd, rd = self.desired.height(t), self.desired.roll(t)
        ff = params.feedforward
        w_ref = ff * hd.dh + params.k_z * (hd.h - x.h)
        Z = params.k_w * params.m_s * (w_ref - x.w) + params.m_s * params.g_s * jnp.cos(x.phi)
        p_ref = ff * rd.dphi + params.k_phi * (rd.phi - x.phi)
        L = params.ixx_s * params.k_p * (p_ref - x.p)
        return wrench_to_thrust(Z, L, params)

    def init(self, x_s0, params):
        return ()

    def step(self, state, t, x_s, params):
        return state, self(t, x_s, params)


@component
class FunctionController:
    """A plain function `(t, x_s, params) -> (F1, F2)` as a stateless controller (static)."""

    fn: Callable = static()

    def init(self, x_s0, params):
        return ()

    def step(self, state, t, x_s, params):
        return state, self.fn(t, x_s, params)


def trajectory_controller(traj) -> TrajectoryController:
    """Eq. 6 tracking `traj`; callable as `(t, x_s, params) -> (F1, F2)` (unclipped)."""
    return TrajectoryController(traj)


def as_controller(c, name: str = "controller"):
    """The controller contract, checked eagerly: a function becomes a `FunctionController`; an
    object with `init` and `step` must be a registered pytree (e.g. `jaxemu.component`) whose
    concrete numbers are finite. None stays None (Eq. 6). TypeError/ValueError otherwise."""
    if c is None:
        return None
    if callable(getattr(c, "init", None)) and callable(getattr(c, "step", None)):
        if not is_pytree_object(c):
            raise TypeError(
                f"{name} {type(c).__name__} has init/step but is not a JAX pytree: register it "
                "(jaxemu.component or jaxemu.register_pytree_dataclass) so that its numbers "
                "are leaves")
        return check_finite(c, name)
    if callable(c):
        return FunctionController(c)
    raise TypeError(f"{name} must be a function (t, x_s, params) -> (F1, F2) or an object with "
                    f"init(x_s0, params) and step(state, t, x_s, params), got "
                    f"{type(c).__name__}")


class LoopPoint(NamedTuple):
    """A point of the spacecraft's closed loop: its state and its controller's state."""
    x: SpacecraftState
    state: Any


def _state_rate(new, old, dt):
    """(new - old) / dt on the real leaves; a zero (float0) tangent on integer/bool leaves."""
    def rate(n, o):
        o = jnp.asarray(o)
        if jnp.issubdtype(o.dtype, jnp.inexact):
            return (jnp.asarray(n, o.dtype) - o) / dt
        return np.zeros(o.shape, jax.dtypes.float0)
    return jax.tree_util.tree_map(rate, new, old)


def _planar_rhs(x, thrust, params: Params):
    return spacecraft_dynamics(x, clip_thrust(*thrust, params), params)


def closed_loop_field(controller, state, params: Params, dt: float | None = None,
                      rhs: Callable | None = None):
    """The spacecraft's closed-loop vector field, for `reference="spacecraft"`.

    With `dt=None`: F(x, t) = f(x, clip(controller.step(state, t, x)), params), the
    controller's state held at `state`. With `dt`: the field of `LoopPoint(x, s)`, in which
    the controller's state moves too, at the rate its own update gives,
    ds/dt = (step(s, t, x).state - s) / dt (its real leaves; integer and boolean leaves are
    held). A controller state that discretises a continuous one (a filter, an integrator)
    then enters the Lie derivatives as that continuous state does. `rhs(x, thrust, params)`
    is the spacecraft's right-hand side with its thruster limits (default the planar one;
    `spacecraft3d.clipped_rhs_3d` in three dimensions).
    """
    rhs = _planar_rhs if rhs is None else rhs
    if dt is None:
        def field(x, t):
            _, thrust = controller.step(state, t, x, params)
            return rhs(x, thrust, params)
        return field

    def augmented(z: LoopPoint, t):
        new, thrust = controller.step(z.state, t, z.x, params)
        return LoopPoint(rhs(z.x, thrust, params), _state_rate(new, z.state, dt))
    return augmented
