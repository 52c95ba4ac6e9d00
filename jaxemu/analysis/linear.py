"""Linearisation by autodiff (beyond the paper; docs/model.md section 13): Jacobians of the plants'
vector fields and of their RK4 steps at a trim point, the exact zero-order-hold discrete
model, and hand-over to scipy.signal and python-control.

    m = jaxemu.linearize("helicopter", params)            # at hover (docs/model.md section 13's trim)
    m = jaxemu.linearize("helicopter", params, x=x_h, u=sticks)   # any point of a rollout
    m.A, m.B, m.C, m.D        # continuous time, dx/dt = A dx + B du, dy = C dx + D du
    m.Ad, m.Bd                # exact ZOH at m.dt: x_k+1 = Ad x_k + Bd u_k
    to_scipy(m), to_scipy(m, discrete=True), to_control(m)   # StateSpace / dlti / control.ss

States, inputs and outputs are deviations from the trim point, in the order and units of the
plant's NamedTuples (`m.states`, `m.inputs`, `m.outputs`).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..plants.helicopter import HelicopterState, Sticks, helicopter_dynamics, trim_stick
from ..core.integrate import rk4_step
from ..core.params import Params
from ..plants.spacecraft import SpacecraftState, spacecraft_dynamics

__all__ = ["LinearModel", "PLANTS", "hover_trim", "linearize", "zoh", "step_jacobians",
           "to_scipy", "to_control"]

#: plant -> (dynamics, state type, input names, default outputs)
PLANTS = {
    "helicopter": (helicopter_dynamics, HelicopterState, ("coll", "roll"), ("h", "phi", "y")),
    "spacecraft": (spacecraft_dynamics, SpacecraftState, ("f1", "f2"), ("h", "phi", "y")),
}


class LinearModel(NamedTuple):
    """A linearisation at (x, u): continuous (A, B, C, D), exact ZOH (Ad, Bd) at dt."""
    A: Any
    B: Any
    C: Any
    D: Any
    Ad: Any
    Bd: Any
    dt: float
    x: Any                 # the trim state (the plant's NamedTuple)
    u: Any                 # the trim input
    states: tuple
    inputs: tuple
    outputs: tuple


def _plant(plant: str):
    if plant not in PLANTS:
        raise ValueError(f"plant must be one of {tuple(PLANTS)}, got {plant!r}")
    return PLANTS[plant]


def hover_trim(plant: str, params: Params):
    """docs/model.md section 13's trim: hover, phi = 0, at rest; the helicopter at theta0 = theta_hover
    with the collective stick that holds it (act_a0 theta_hover / act_b0), the spacecraft with
    m_s g_s / 2 on each thruster. Altitude 0 (the dynamics do not depend on it)."""
    f, cls, _, _ = _plant(plant)
    dt = jnp.result_type(float)
    z = jnp.zeros((), dt)
    if plant == "helicopter":
        x = HelicopterState(z, z, z, z, params.theta_hover + z, z, z, z)
        return x, Sticks(trim_stick(params) + z, z)
    half = 0.5 * params.m_s * params.g_s + z
    return SpacecraftState(z, z, z, z, z, z), (half, half)


def zoh(A, B, dt: float):
    """Exact zero-order-hold discretisation: [Ad Bd; 0 I] = expm([A B; 0 0] dt)."""
    n, m = A.shape[0], B.shape[1]
    M = jnp.zeros((n + m, n + m), A.dtype).at[:n, :n].set(A).at[:n, n:].set(B)
    E = jax.scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def _flat(f, cls, x0, u0, params):
    """f as a function of flat state and input vectors."""
    def g(xv, uv):
        dx = f(cls(*xv), tuple(uv), params)
        return jnp.stack(list(dx))
    return g, jnp.stack(list(x0)), jnp.stack(list(u0))


def linearize(plant: str, params: Params, x=None, u=None, *, dt: float = 0.01,
              outputs: tuple | None = None) -> LinearModel:
    """Linearise `plant` ("helicopter" | "spacecraft") at state `x` and input `u` (default:
    `hover_trim`) by `jax.jacfwd` of its vector field; C picks `outputs` (state names,
    default h, phi, y), D = 0; Ad, Bd by `zoh`. Traceable (jit / vmap / grad)."""
    f, cls, inputs, default_out = _plant(plant)
    if x is None or u is None:
        x0, u0 = hover_trim(plant, params)
        x = x0 if x is None else x
        u = u0 if u is None else u
    g, xv, uv = _flat(f, cls, x, u, params)
    A = jax.jacfwd(g, 0)(xv, uv)
    B = jax.jacfwd(g, 1)(xv, uv)
    outputs = default_out if outputs is None else tuple(outputs)
    unknown = [o for o in outputs if o not in cls._fields]
    if unknown:
        raise ValueError(f"unknown outputs {unknown}; the states are {cls._fields}")
    C = jnp.stack([jnp.eye(len(cls._fields), dtype=A.dtype)[cls._fields.index(o)]
                   for o in outputs])
    D = jnp.zeros((len(outputs), len(inputs)), A.dtype)
    Ad, Bd = zoh(A, B, dt)
    return LinearModel(A, B, C, D, Ad, Bd, float(dt), cls(*x), tuple(u), cls._fields, inputs,
                       outputs)


def step_jacobians(plant: str, params: Params, x=None, u=None, *, dt: float = 0.01):
    """(d x_k+1 / d x_k, d x_k+1 / d u_k) of the RK4 step the simulator actually takes: the
    Jacobians of `rk4_step` (equal to `zoh` of the field's Jacobians to O(dt^5))."""
    f, cls, _, _ = _plant(plant)
    if x is None or u is None:
        x0, u0 = hover_trim(plant, params)
        x = x0 if x is None else x
        u = u0 if u is None else u
    xv, uv = jnp.stack(list(x)), jnp.stack(list(u))
    step = lambda a, b: jnp.stack(list(rk4_step(f, cls(*a), tuple(b), params, dt)))
    return jax.jacfwd(step, 0)(xv, uv), jax.jacfwd(step, 1)(xv, uv)


def to_scipy(m: LinearModel, discrete: bool = False):
    """scipy.signal.StateSpace (continuous) or its discrete ZOH form (`dlti`, dt = m.dt)."""
    import scipy.signal
    A, B, C, D = (np.asarray(v, float) for v in (m.A, m.B, m.C, m.D))
    if discrete:
        return scipy.signal.StateSpace(np.asarray(m.Ad, float), np.asarray(m.Bd, float), C, D,
                                       dt=m.dt)
    return scipy.signal.StateSpace(A, B, C, D)


def to_control(m: LinearModel, discrete: bool = False):
    """python-control `ss` (an optional dependency: pip install control)."""
    try:
        import control
    except ImportError:
        raise ImportError("to_control needs python-control: pip install control "
                          "(or jaxemu[analysis])") from None
    A, B, C, D = (np.asarray(v, float) for v in (m.A, m.B, m.C, m.D))
    kw = dict(states=list(m.states), inputs=list(m.inputs), outputs=list(m.outputs))
    if discrete:
        return control.ss(np.asarray(m.Ad, float), np.asarray(m.Bd, float), C, D, m.dt, **kw)
    return control.ss(A, B, C, D, **kw)
