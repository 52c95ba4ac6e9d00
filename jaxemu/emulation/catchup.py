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

Within the stick limits (with saturation on, the default): a short horizon asks for large
sticks, and on tilted starts (the tilt asks for more thrust: a larger theta_req(0)) the N-step
sticks leave the collective's limits, the clipped sequence misses, and the error grows instead
(measured in docs/3d.md "Tuning in 3-D"). So the horizon is the shortest of N, N + 1, ..., 2N whose sticks, added to the
collective reference of step 0, stay inside the emulator's model's [coll_min, coll_max] (2N's
when none does): the reference of the later steps is taken as step 0's (it moves little in
2N steps), the law's feedback terms as zero (no error yet at the start).

The corrections are recomputed at every step and kept from step 0 (`jnp.where`: a scan has no
cheaper branch under vmap); at N = 5 that is a few 2 x 2 products a horizon a step. With N = 5
(50 ms) the default margin-constrained feedback gains' held-out max|e_z| falls from 0.034 m to
about 0.006 m (docs/bound.md).
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.params import Params

__all__ = ["CatchUpState", "catch_up_init", "actuator_step_map", "catch_up_sticks",
           "catch_up_within", "catch_up_step"]


class CatchUpState(NamedTuple):
    sticks: Any      # (2N,) or (N,) the corrections [rad] decided at step 0
    k: Any           # the step index (int32)


def catch_up_init(n: int, dtype, within: bool = True) -> CatchUpState:
    """The state of an n-step catch-up (2n corrections with `within`: `catch_up_step`)."""
    return CatchUpState(jnp.zeros((2 * n if within else n,), dtype), jnp.zeros((), jnp.int32))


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


def _horizons(m0, model: Params, dt: float, lo: int, hi: int):
    """(K, hi) least-norm sticks [rad] of the horizons m = lo .. hi (row m - lo, zero past m),
    all at once (module docstring): with p_j = M^j g, horizon m's normal matrix is the sum of
    p_j p_j^T over j < m (a cumulative sum) and its sticks c_k = p_(m-1-k) . y_m, y_m solving
    it against -M^m m0 (2 x 2, closed form: no LAPACK call in compiled code,
    docs/performance.md). Vectorised over the horizons, so the program does not grow with hi^2."""
    M, g = actuator_step_map(model, dt)
    cols, Mn = [g], [jnp.eye(2, dtype=M.dtype)]
    for _ in range(hi):
        cols.append(M @ cols[-1])
        Mn.append(M @ Mn[-1])
    P = jnp.stack(cols[:hi])                                  # (hi, 2): p_0 .. p_(hi-1)
    ms = jnp.arange(lo, hi + 1)
    S = jnp.cumsum(P[:, :, None] * P[:, None, :], axis=0)[ms - 1]     # (K, 2, 2)
    rhs = -jnp.stack(Mn)[ms] @ m0                                  # (K, 2)
    a, b, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
    det = a * d - b * b
    y = jnp.stack([d * rhs[:, 0] - b * rhs[:, 1], a * rhs[:, 1] - b * rhs[:, 0]], -1)
    y = y / jnp.where(ms == 1, 1.0, det)[:, None]                 # (m = 1: replaced below)
    k = jnp.arange(hi)
    idx = ms[:, None] - 1 - k[None, :]                             # (K, hi)
    c = jnp.where(idx >= 0, jnp.sum(P[jnp.maximum(idx, 0)] * y[:, None, :], -1), 0.0)
    if lo == 1:                          # one step cannot zero both: the least-squares one
        c = c.at[0].set(jnp.where(k == 0, (P[0] @ rhs[0]) / (P[0] @ P[0]), 0.0))
    return c


def catch_up_sticks(m0, model: Params, dt: float, n: int):
    """The least-norm (n,) stick corrections [rad] that take the actuator mismatch m0 =
    (theta error [rad], rate error [rad/s]) to zero after n steps (module docstring)."""
    return _horizons(m0, model, dt, n, n)[0]


def catch_up_within(m0, base, model: Params, dt: float, n: int):
    """(2n,) corrections [rad]: those of the shortest horizon in n .. 2n whose sticks base +
    c_k stay in the model's [coll_min, coll_max], zero-padded (2n's when none does; module
    docstring). `base`: the collective reference [rad] they are added to (the law's own terms,
    e.g. the D d2z_s of Eq. 15, are not in it: ~2e-4 rad with tuned gains; the literal law
    does not add its reference to the stick, so there the test is only nominal)."""
    lo = max(n, 2)                       # one step only nears the target: 2 steps reach it
    c = _horizons(m0, model, dt, lo, 2 * n)                        # (2n - lo + 1, 2n)
    valid = jnp.arange(2 * n)[None, :] < jnp.arange(lo, 2 * n + 1)[:, None]
    s = base + c
    fits = jnp.all(~valid | ((s >= model.coll_min) & (s <= model.coll_max)), axis=1)
    return c[jnp.where(jnp.any(fits), jnp.argmax(fits), c.shape[0] - 1)]


def catch_up_step(state: CatchUpState, theta_req, dtheta_req, base, model: Params, dt: float,
                  n: int, within: bool = True):
    """(the correction of this step [rad], the next state): at step 0 the corrections are
    decided from the mismatch with the actuator's known start (theta_hover, at rest); with
    `within` (saturation on) over the shortest horizon n .. 2n that keeps base + c in the
    collective's limits (`catch_up_within`), else over n steps. The state holds 2n (or n)
    corrections."""
    m0 = jnp.stack([model.theta_hover - theta_req, -dtheta_req])
    first = state.k == 0
    fresh = catch_up_within(m0, base, model, dt, n) if within else catch_up_sticks(m0, model,
                                                                                    dt, n)
    sticks = jnp.where(first, fresh, state.sticks)
    size = sticks.shape[0]
    corr = jnp.where(state.k < size, sticks[jnp.minimum(state.k, size - 1)], 0.0)
    return corr, CatchUpState(sticks, state.k + 1)
