"""Classic fourth-order Runge-Kutta with a zero-order-hold input (docs/model.md section 6)."""
from __future__ import annotations

from typing import Callable, TypeVar

import jax

__all__ = ["rk4_step"]

X = TypeVar("X")


def _axpy(a, dx, x):
    return jax.tree_util.tree_map(lambda xi, di: xi + a * di, x, dx)


def rk4_step(f: Callable, x: X, u, params, dt) -> X:
    """Advance `x` over one step `dt` of `dx/dt = f(x, u, params)`, holding `u` constant.

    `x` may be any pytree (the plant states are NamedTuples); `f` returns a pytree of the same
    structure. The weights are the classic 1/6, 2/6, 2/6, 1/6.
    """
    k1 = f(x, u, params)
    k2 = f(_axpy(dt / 2, k1, x), u, params)
    k3 = f(_axpy(dt / 2, k2, x), u, params)
    k4 = f(_axpy(dt, k3, x), u, params)
    return jax.tree_util.tree_map(
        lambda xi, a, b, c, d: xi + (dt / 6) * (a + 2 * b + 2 * c + d), x, k1, k2, k3, k4)
