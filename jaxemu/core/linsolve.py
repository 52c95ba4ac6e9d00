"""Small dense linear solves written in plain jnp ops (no LAPACK custom call).

Why not `jnp.linalg.solve`: on the CPU, jaxlib 0.10's LAPACK kernels split a batch of
systems over XLA's intra-op thread pool and wait for the pieces. When two such kernels run
at once (independent ops in one program, e.g. the margins of two loops, or the forward and
backward solves of a gradient), each can hold a pool thread while waiting for work queued
behind the other; on a 2-thread pool this was seen to wait for ever (a margin penalty of
four composed loops hung; the CI run of the suite hung once). The systems solved inside
jit-compiled code here are small (a PID loop's 2 or 4 states at 2048 frequencies, the 3x3
normal equations of the parameter estimator at every step of every scenario), so Gaussian
elimination with partial pivoting, unrolled and vectorised over the batch, costs little, has
no thread pool of its own and differentiates through ordinary ops. It is for small n: the
program grows as n^2 (n = 22 compiles in ~9 s, its gradient in ~15 s, and runs 2-10x slower
than LAPACK), so the composed loops (n = 22, `jaxemu.analysis.composed`) keep LAPACK, one unbatched
solve per frequency under `lax.map`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["solve"]


@jax.jit
def solve(M, b):
    """x with M x = b, by Gaussian elimination with row (partial) pivoting.

    M: (..., n, n), real or complex; b: (n,) or (..., n, k) (numpy 2's rule: only a 1-d b is
    a vector), broadcast against M's batch.
    Unrolled over n (static), vectorised over the batch: meant for small n (<= 8). Singular
    M gives inf/nan, as LAPACK's getrf/getrs would.
    """
    M = jnp.asarray(M)
    b = jnp.asarray(b)
    if M.ndim < 2 or M.shape[-2] != M.shape[-1]:
        raise ValueError(f"M must be (..., n, n), got shape {M.shape}")
    if b.ndim < 1:
        raise ValueError(f"b must be (n,) or (..., n, k), got shape {b.shape}")
    n = M.shape[-1]
    vec = b.ndim == 1
    if vec:
        b = b[..., None]
    if b.shape[-2] != n:
        raise ValueError(f"b must have {n} rows, got shape {b.shape}")
    dtype = jnp.result_type(M, b)
    if not jnp.issubdtype(dtype, jnp.inexact):            # integers: solve in floating point
        dtype = jnp.result_type(float)
    batch = jnp.broadcast_shapes(M.shape[:-2], b.shape[:-2])
    A = jnp.concatenate([jnp.broadcast_to(M, batch + M.shape[-2:]).astype(dtype),
                         jnp.broadcast_to(b, batch + b.shape[-2:]).astype(dtype)], axis=-1)
    rows = jnp.arange(n)
    for k in range(n - 1):
        p = k + jnp.argmax(jnp.abs(A[..., k:, k]), axis=-1)             # pivot row (...,)
        row_k = A[..., k, :]
        row_p = jnp.take_along_axis(A, p[..., None, None], axis=-2)[..., 0, :]
        at_k = (rows == k)[:, None]
        at_p = rows[:, None] == p[..., None, None]
        A = jnp.where(at_k, row_p[..., None, :], jnp.where(at_p, row_k[..., None, :], A))
        f = A[..., k + 1:, k] / A[..., k, k][..., None]                   # multipliers
        A = A.at[..., k + 1:, :].add(-f[..., :, None] * A[..., k, None, :])
    U, y = A[..., :, :n], A[..., :, n:]
    xs = [None] * n
    for i in range(n - 1, -1, -1):                                       # back substitution
        r = y[..., i, :]
        if i < n - 1:
            r = r - jnp.einsum("...j,...jk->...k", U[..., i, i + 1:], jnp.stack(xs[i + 1:], -2))
        xs[i] = r / U[..., i, i, None]
    x = jnp.stack(xs, axis=-2)
    return x[..., 0] if vec else x
