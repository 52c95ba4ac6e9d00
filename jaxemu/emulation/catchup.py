"""The collective catch-up (beyond the model contract, off by default: docs/model.md section 16.3).

The inversion's collective reference `delta_collref = (theta'' + a1 theta' + a0 theta) / b0`
(Eq. 7 inverted, docs/model.md section 5) flies the collective actuator along theta_req(t) only
if the actuator already is on it. It is not at the start: docs/model.md section 6 starts the
helicopter at rest at `theta_hover` with `dtheta0 = 0`, while the pitch the spacecraft's motion
asks for, theta_req(0), and its rate, theta_req'(0), differ (the spacecraft's thrust falls from
hover from the first step: theta_req'(0) = -0.40 rad/s on the steepest default landing). The
actuator then lags for the first tenths of a second, and so does the helicopter's height
(docs/bound.md).

`catch_up = N` adds to the collective reference of steps 0 .. N-1 the least-norm stick sequence
c that brings that mismatch to zero at step N on the emulator's own model of the actuator: with
m_0 = (theta_hover - theta_req(0), -theta_req'(0)) and the actuator's one-step map under a held
stick, x_{k+1} = M x_k + g delta_k (the classic RK4 step the plants use, docs/model.md section 6,
of the linear second-order actuator: exact for it), the mismatch obeys m_{k+1} = M m_k + g c_k,
and c solves [M^(N-1) g, ..., M g, g] c = -M^N m_0 with the least norm. Everything it uses is the
emulator's: the model's constants, the known initial state of section 6 and the inversion's own
theta_req at t = 0; nothing is measured on the helicopter, so the feedback loops and their
margins (section 13) are unchanged. The start it assumes is the model's theta_hover: where the
plant differs (Monte-Carlo spreads, an identified model), the catch-up aims at the nominal start.
The corrections are recomputed at every step and kept from step 0 (`jnp.where`: a scan has no
cheaper branch under vmap); at N = 5 that is a few 2 x 2 products a step. With N = 5 (50 ms)
the default margin-constrained feedback gains' held-out max|e_z| falls from 0.034 m to about
0.006 m (docs/bound.md).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.params import Params

__all__ = ["CatchUpState", "catch_up_init", "actuator_step_map", "catch_up_sticks",
           "catch_up_step"]


class CatchUpState(NamedTuple):
    sticks: Any      # (N,) the corrections [rad] decided at step 0
    k: Any           # the step index (int32)


def catch_up_init(n: int, dtype) -> CatchUpState:
    return CatchUpState(jnp.zeros((n,), dtype), jnp.zeros((), jnp.int32))


def actuator_step_map(model: Params, dt: float):
    """(M (2, 2), g (2,)): one classic RK4 step of dx/dt = A x + b delta, x = (theta0,
    dtheta0), delta held: M = sum_{j<=4} (dt A)^j / j!, g = dt sum_{j<=3} (dt A)^j / (j+1)! b
    (RK4 is exact to fourth order for a linear system; this is the plant's own step)."""
    A = jnp.array([[0.0, 1.0], [-model.act_a0, -model.act_a1]])
    b = jnp.stack([jnp.zeros_like(model.act_b0), model.act_b0])
    hA = dt * A
    eye = jnp.eye(2, dtype=hA.dtype)
    hA2 = hA @ hA
    hA3 = hA2 @ hA
    M = eye + hA + hA2 / 2 + hA3 / 6 + hA3 @ hA / 24
    g = dt * (eye + hA / 2 + hA2 / 6 + hA3 / 24) @ b
    return M, g


def catch_up_sticks(m0, model: Params, dt: float, n: int):
    """The least-norm (n,) stick corrections [rad] that take the actuator mismatch m0 =
    (theta error [rad], rate error [rad/s]) to zero after n steps (module docstring)."""
    M, g = actuator_step_map(model, dt)
    cols, p, Mn = [], g, jnp.eye(2, dtype=M.dtype)
    for _ in range(n):                   # columns M^j g, j = 0 .. n-1 (then reversed), and M^n
        cols.append(p)
        p, Mn = M @ p, M @ Mn
    G = jnp.stack(cols[::-1], axis=1)                     # (2, n): [M^(n-1) g, ..., g]
    rhs = -Mn @ m0
    if n == 1:                           # one step cannot zero both: the least-squares one
        return (G.T @ rhs) / jnp.sum(G * G)
    # the 2 x 2 normal matrix solved in closed form: no LAPACK call in compiled code
    # (docs/performance.md)
    (a, b), (_, d) = G @ G.T
    det = a * d - b * b
    y = jnp.stack([d * rhs[0] - b * rhs[1], a * rhs[1] - b * rhs[0]]) / det
    return G.T @ y


def catch_up_step(state: CatchUpState, theta_req, dtheta_req, model: Params, dt: float,
                  n: int):
    """(the correction of this step [rad], the next state): at step 0 the corrections are
    decided from the mismatch with the actuator's known start (theta_hover, at rest)."""
    m0 = jnp.stack([model.theta_hover - theta_req, -dtheta_req])
    first = state.k == 0
    sticks = jnp.where(first, catch_up_sticks(m0, model, dt, n), state.sticks)
    corr = jnp.where(state.k < n, sticks[jnp.minimum(state.k, n - 1)], 0.0)
    return corr, CatchUpState(sticks, state.k + 1)
