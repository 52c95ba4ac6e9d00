"""Stability margins of the `feedback` law's height and roll loops (docs/model.md section 13).

Each loop is single-input single-output at the trim point (and along a rollout, where the
helicopter is linearised at its state: roll feeds heave through cos(phi), never the reverse,
so the loops stay SISO). The plant P(z) is the exact ZOH model of the channel at dt; the
controller is the PID of Eq. 11/12 as discretised, C(z) = k + kd (1 - z^-1)/dt +
ki dt/(1 - z^-1), on e = spacecraft - helicopter; L(z) = C(z) P(z), broken at the
helicopter's stick input, with negative feedback.

Margins on z = exp(j w dt), 0 < w < pi/dt, each taken where python-control's
`stability_margins` takes it: the gain margin at the phase crossover (L real and negative)
nearest to instability (smallest |log GM|; `inf` without one), the phase margin at the gain
crossover (|L| = 1) with the smallest |PM|, the delay margin = that PM [rad] / that
crossover frequency; Ms = max |1/(1 + L)|; the symmetric disk margin
alpha = 1 / max |1/(1 + L) - 1/2| with its gain range [(2 - alpha)/(2 + alpha),
(2 + alpha)/(2 - alpha)] and phase range +-2 atan(alpha/2). A loop whose closed-loop poles
lie outside the unit circle is reported as unstable instead (in `loop_margins`, with ki = 0
the PID's unused integral state, an eigenvalue 1 that no signal of the loop sees, is left
out: a PD loop is not marginal).

Two executors: `loop_margins` (NumPy, crossings refined by root finding: the report, the
CLI, the checks against python-control) and `grid_margins` (JAX, crossings interpolated on
a dense grid: differentiable, for `margin_penalty` in tuning and for margins along rollouts).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import linsolve
from ..emulation.emulator import Gains
from .linear import linearize, zoh
from ..core.params import Params

__all__ = ["LOOPS", "LOOPS_3D", "loops_of", "loop_plant", "pid_gains", "loop_response", "closed_loop_matrix",
           "loop_margins", "grid_margins", "GridMargins", "margins_from_response",
           "margins_along", "frequency_grid", "loop_transfer_function",
           "margins_of", "spectral_radius", "np_transfer"]

LOOPS = ("height", "roll")
#: The loops of the 3-D feedback law (docs/model.md section 14): at hover the pitch loop
#: k14/(s (s + k15)) and the yaw loop k16/(s (s + k17)) join the planar two, each SISO (the
#: collective drives yaw through k_qz, yaw drives nothing back).
LOOPS_3D = LOOPS + ("pitch", "yaw")
#: (channel states, input index, output state) of each loop in the helicopter's state
_CHANNEL = {"height": ((0, 1, 4, 5), 0, 0), "roll": ((2, 3), 1, 2)}
#: (effectiveness, damping) constants of the 3-D attitude loops' second-order plants
_ATTITUDE = {"pitch": ("k14", "k15"), "yaw": ("k16", "k17")}


def loops_of(gains) -> tuple:
    """The loops a gain set closes: LOOPS, or LOOPS_3D for `Gains3D` (15 gains)."""
    return LOOPS_3D if len(gains) == 15 else LOOPS


def _check_loop(loop):
    if loop not in LOOPS_3D:
        raise ValueError(f"loop must be one of {LOOPS_3D}, got {loop!r}")


def _attitude_plant(loop: str, params: Params, dt: float):
    """(Ad, Bd, C) of theta/delta_pitch = k14/(s (s + k15)) or psi/delta_yaw = k16/(s (s +
    k17)) at hover (states angle, body rate), exact ZOH."""
    b, a = (getattr(params, k) for k in _ATTITUDE[loop])
    A = jnp.array([[0.0, 1.0], [0.0, 0.0]]).at[1, 1].set(-a)
    B = jnp.array([[0.0], [0.0]]).at[1, 0].set(b)
    Ad, Bd = zoh(A, B, dt)
    return Ad, Bd, jnp.array([[1.0, 0.0]], A.dtype)


def loop_plant(loop: str, params: Params, *, dt: float = 0.01, x_h=None, sticks=None):
    """(Ad, Bd, C) of the loop's channel, exact ZOH at dt, linearised at hover or at the
    helicopter state `x_h` with `sticks` (docs/model.md section 13: P_h = act_b0 z_theta / ((s^2 + act_a1 s +
    act_a0) s (s - z_w)), P_phi = k12 / (s (s + k13)) at hover)."""
    _check_loop(loop)
    if loop in _ATTITUDE:
        if x_h is not None:
            raise ValueError(f"the {loop} loop is linearised at hover only (docs/model.md "
                             "section 14); margins along a rollout are planar")
        return _attitude_plant(loop, params, dt)
    m = linearize("helicopter", params, x_h, sticks, dt=dt)
    idx, i_u, i_y = _CHANNEL[loop]
    ix = jnp.asarray(idx)
    A = m.A[ix][:, ix]
    B = m.B[ix][:, i_u:i_u + 1]
    Ad, Bd = zoh(A, B, dt)
    C = jnp.zeros((1, len(idx)), A.dtype).at[0, idx.index(i_y)].set(1.0)
    return Ad, Bd, C


# one compiled program per loop and dt for the NumPy executors (`loop_margins`,
# `loop_transfer_function`): run eagerly, the linearisation and the ZOH were ~130 small
# compiled operations, 7 s at a process's first margins (measured)
_plant_jit = jax.jit(lambda loop, params, dt, x_h, sticks: loop_plant(
    loop, params, dt=dt, x_h=x_h, sticks=sticks), static_argnums=(0, 2))
_closed_jit = jax.jit(lambda gains, loop, params, dt, plant: closed_loop_matrix(
    gains, loop, params, dt=dt, plant=plant), static_argnums=(1, 3))


def pid_gains(gains: Gains, loop: str):
    """(k, kd, ki) of the loop's PID (Eq. 11 for height, Eq. 12 for roll; in 3-D the pitch
    and yaw channels' of `Gains3D`)."""
    _check_loop(loop)
    name = {"height": "coll"}.get(loop, loop)
    return tuple(getattr(gains, f"{p}_{name}") for p in ("k", "kd", "ki"))


def frequency_grid(dt: float, n: int = 2048, lo: float = 1e-4):
    """Log-spaced frequencies [rad/s] in (0, pi/dt)."""
    return np.geomspace(lo, math.pi / dt * (1 - 1e-6), n)


def loop_response(gains: Gains, loop: str, params: Params, omega, *, dt: float = 0.01,
                  x_h=None, sticks=None, plant=None):
    """L(exp(j w dt)) = C(z) P(z) at the frequencies `omega` [rad/s] (JAX, complex)."""
    Ad, Bd, C = loop_plant(loop, params, dt=dt, x_h=x_h, sticks=sticks) if plant is None \
        else plant
    k, kd, ki = pid_gains(gains, loop)
    w = jnp.asarray(omega)
    z = jnp.exp(1j * w * dt)
    n = Ad.shape[0]
    eye = jnp.eye(n, dtype=z.dtype)
    # no LAPACK here (jaxemu.core.linsolve says why): the batched kernels were seen to deadlock
    res = linsolve.solve(z[:, None, None] * eye - Ad, Bd.astype(z.dtype))
    P = jnp.einsum("j,wjk->w", C[0].astype(z.dtype), res)
    zi = 1.0 / z
    return (k + kd * (1 - zi) / dt + ki * dt / (1 - zi)) * P


def closed_loop_matrix(gains: Gains, loop: str, params: Params, *, dt: float = 0.01,
                       x_h=None, sticks=None, plant=None):
    """The closed loop's state matrix: the plant channel and the PID's two states
    (I_{k-1}, e_{k-1}), with e = -y (regulation)."""
    Ad, Bd, C = loop_plant(loop, params, dt=dt, x_h=x_h, sticks=sticks) if plant is None \
        else plant
    k, kd, ki = pid_gains(gains, loop)
    ke = k + kd / dt + ki * dt                    # u = ke e + ki I_{k-1} - kd/dt e_{k-1}
    top = jnp.concatenate([Ad - ke * Bd @ C, ki * Bd, -kd / dt * Bd], axis=1)
    integ = jnp.concatenate([-dt * C, jnp.ones((1, 1)), jnp.zeros((1, 1))], axis=1)
    prev = jnp.concatenate([-C, jnp.zeros((1, 2))], axis=1)
    return jnp.concatenate([top, integ.astype(top.dtype), prev.astype(top.dtype)], axis=0)


def loop_transfer_function(gains: Gains, loop: str, params: Params, *, dt: float = 0.01):
    """(num, den) of L(z) in powers of z, highest first (for python-control / scipy peers)."""
    import scipy.signal
    _check_loop(loop)
    Ad, Bd, C = (np.asarray(v, float) for v in _plant_jit(loop, params, float(dt), None, None))
    num_p, den_p = scipy.signal.ss2tf(Ad, Bd, C, np.zeros((1, 1)))
    k, kd, ki = (float(v) for v in pid_gains(gains, loop))
    # C(z) = (k + kd/dt + ki dt) - (k + 2 kd/dt) z^-1 + kd/dt z^-2, over (1 - z^-1)
    num_c = np.array([k + kd / dt + ki * dt, -(k + 2 * kd / dt), kd / dt])
    den_c = np.array([1.0, -1.0, 0.0])
    return np.polymul(num_c, num_p[0]), np.polymul(den_c, den_p)


# ---------------------------------------------------------------- NumPy, refined crossings

def _brent(f, a, b):
    import scipy.optimize
    return scipy.optimize.brentq(f, a, b, xtol=1e-14, rtol=4 * np.finfo(float).eps)


def _refined_max(g, w, i):
    """max of g around grid index i (bounded scalar minimisation of -g)."""
    import scipy.optimize
    lo, hi = w[max(i - 1, 0)], w[min(i + 1, len(w) - 1)]
    if hi <= lo:
        return float(g(w[i])), float(w[i])
    r = scipy.optimize.minimize_scalar(lambda x: -g(x), bounds=(lo, hi), method="bounded",
                                       options={"xatol": 1e-12 * hi})
    best = max((float(g(w[i])), float(w[i])), (-float(r.fun), float(r.x)))
    return best


def loop_margins(gains: Gains, loop: str, params: Params, *, dt: float = 0.01, x_h=None,
                 sticks=None, n: int = 4000) -> dict:
    """The margins of docs/model.md section 13 (see the module docstring) of a feedback loop, crossings
    refined to machine precision by root finding. Keys: gain_margin_db, phase_margin_deg,
    disk_alpha, disk_gain_range, disk_phase_deg, delay_margin_s, gain_crossover_rad_s,
    phase_crossover_rad_s, ms, stable, closed_loop_poles (infinite values as float inf)."""
    _check_loop(loop)
    plant = tuple(np.asarray(v, float) for v in _plant_jit(loop, params, float(dt), x_h, sticks))
    g = type(gains)(*(float(v) for v in gains))
    M = np.asarray(_closed_jit(g, loop, params, float(dt), plant), float)
    if pid_gains(g, loop)[2] == 0.0:
        # ki = 0: the PID's integral state feeds nothing (its column is ki Bd = 0), so its
        # eigenvalue 1 is no pole of the loop (neither the stick nor the output sees it);
        # it would read as marginal instability of every PD loop
        i = plant[0].shape[0]
        M = np.delete(np.delete(M, i, 0), i, 1)
    poles = np.linalg.eigvals(M)
    return margins_of(lambda w: _np_response(g, loop, plant, w, dt), poles, dt, n)


def margins_of(response, poles, dt: float, n: int = 4000) -> dict:
    """docs/model.md section 13's margins of any discrete SISO loop: `response(w)` -> L(exp(j w dt)) for an
    array of w [rad/s], `poles` its closed-loop poles (stability)."""
    stable = bool(np.max(np.abs(poles)) < 1.0)
    L = lambda w: complex(np.asarray(response(np.atleast_1d(w)))[0])
    w = frequency_grid(dt, n)
    Lw = np.asarray(response(w))
    # phase crossovers: Im L = 0 with Re L < 0
    gms = []
    im = Lw.imag
    for i in np.where(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        wc = _brent(lambda x: L(x).imag, w[i], w[i + 1])
        if L(wc).real < 0:
            gms.append((1.0 / abs(L(wc)), wc))
    # gain crossovers: |L| = 1
    pms = []
    mag = np.log(np.abs(Lw))
    for i in np.where(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0)[0]:
        wc = _brent(lambda x: math.log(abs(L(x))), w[i], w[i + 1])
        pm = float(np.remainder(np.angle(L(wc), deg=True), 360.0) - 180.0)
        pms.append((pm, wc))
    S = lambda x: 1.0 / abs(1.0 + L(x))
    Sh = lambda x: abs(1.0 / (1.0 + L(x)) - 0.5)
    ms, _ = _refined_max(S, w, int(np.argmax(1.0 / np.abs(1.0 + Lw))))
    sh, _ = _refined_max(Sh, w, int(np.argmax(np.abs(1.0 / (1.0 + Lw) - 0.5))))
    if gms:
        gm, wpc = min(gms, key=lambda p: abs(math.log(p[0])))
        gm_db = 20 * math.log10(gm)
    else:
        gm_db, wpc = math.inf, math.nan
    if pms:
        pm, wgc = min(pms, key=lambda p: abs(p[0]))
        dm = math.radians(pm) / wgc
    else:
        pm, wgc, dm = math.inf, math.nan, math.inf
    alpha = 1.0 / sh
    hi = (2 + alpha) / (2 - alpha) if alpha < 2 else math.inf
    return {"gain_margin_db": gm_db, "phase_margin_deg": pm, "disk_alpha": alpha,
            "disk_gain_range": [(2 - alpha) / (2 + alpha) if alpha < 2 else 0.0, hi],
            "disk_phase_deg": math.degrees(2 * math.atan(alpha / 2)), "delay_margin_s": dm,
            "gain_crossover_rad_s": wgc, "phase_crossover_rad_s": wpc, "ms": ms,
            "stable": stable, "closed_loop_poles": [complex(p) for p in poles]}


def np_transfer(A, B, C, z):
    """C (zI - A)^-1 B of a SISO state-space model (NumPy) at the points z (1-D): one batched
    LAPACK solve over all of them (NumPy's gufunc solves each matrix as a single call does:
    the same numbers as a loop over z, 10-30x faster at the 4000 points of a margin grid)."""
    z = np.asarray(z)
    n = A.shape[0]
    X = np.linalg.solve(z[:, None, None] * np.eye(n) - A,
                        np.broadcast_to(B, (z.shape[0], *B.shape)))
    return (C @ X)[:, 0, 0]


def _np_response(g, loop, plant, w, dt):
    Ad, Bd, C = plant
    z = np.exp(1j * np.asarray(w) * dt)
    P = np_transfer(Ad, Bd, C, z)
    k, kd, ki = pid_gains(g, loop)
    zi = 1.0 / z
    return (k + kd * (1 - zi) / dt + ki * dt / (1 - zi)) * P


# ------------------------------------------------------------ JAX, interpolated crossings

class GridMargins(NamedTuple):
    """Margins from the frequency response on a grid (`grid_margins`), differentiable."""
    gain_margin_db: Any     # of the phase crossover nearest to instability (+inf: none)
    phase_margin_deg: Any   # at the gain crossover with the smallest |PM| (+inf: none)
    delay_margin_s: Any
    gain_crossover_rad_s: Any
    ms: Any                 # smooth maximum of |S|: log-sum-exp at temperature `soft` in log
                            # units, at most soft * log(n) (0.8 %) above the grid maximum
    spectral_radius: Any    # of the closed loop (< 1: stable)


def spectral_radius(A):
    """max |eigenvalue| of A, twice differentiable where the eigenvalues are distinct (JAX's
    eigenvector derivatives, opted in: they hold for distinct eigenvalues, the generic case
    of these loops; the tuner's curvature scales need second derivatives)."""
    w = jax.lax.linalg.eig(A, compute_left_eigenvectors=False,
                           compute_right_eigenvectors=False, enable_eigvec_derivs=True)[0]
    return jnp.max(jnp.abs(w))


def _interp_crossings(f, w, extra):
    """Fractions and masks of the sign changes of f between grid points, and `extra`
    (a list of arrays) linearly interpolated there."""
    a, b = f[:-1], f[1:]
    mask = (a * b) < 0
    frac = jnp.where(mask, a / jnp.where(mask, a - b, 1.0), 0.0)
    lw = jnp.log(w)
    wc = jnp.exp(lw[:-1] + frac * (lw[1:] - lw[:-1]))
    return mask, wc, [e[:-1] + frac * (e[1:] - e[:-1]) for e in extra]


def grid_margins(gains: Gains, loop: str, params: Params, *, dt: float = 0.01, omega=None,
                 x_h=None, sticks=None, soft: float = 1e-3) -> GridMargins:
    """docs/model.md section 13's margins from L on a log grid (default 2048 points in (1e-4, pi/dt)),
    crossings linearly interpolated in log w; differentiable in gains and params (almost
    everywhere: which crossover is nearest to instability is piecewise constant)."""
    w = jnp.asarray(frequency_grid(dt) if omega is None else omega)
    plant = loop_plant(loop, params, dt=dt, x_h=x_h, sticks=sticks)
    L = loop_response(gains, loop, params, w, dt=dt, plant=plant)
    rho = spectral_radius(closed_loop_matrix(gains, loop, params, dt=dt, plant=plant))
    return margins_from_response(L, w, rho, soft)


def margins_from_response(L, w, rho, soft: float = 1e-3) -> GridMargins:
    """GridMargins of a loop's frequency response L on the grid w and its closed loop's
    spectral radius rho."""
    logmag = jnp.log(jnp.abs(L))
    phase = jnp.unwrap(jnp.angle(L))
    # phase crossovers: Im L changes sign with Re L < 0
    m_pc, _, (lm_pc, re_pc) = _interp_crossings(L.imag, w, [logmag, L.real])
    m_pc = m_pc & (re_pc < 0)
    gm_log = jnp.where(m_pc, -lm_pc, jnp.inf)            # log GM = -log|L|
    i = jnp.argmin(jnp.abs(gm_log))
    gm_db = jnp.where(jnp.any(m_pc), gm_log[i] * 20 / jnp.log(10.0), jnp.inf)
    # gain crossovers: log|L| changes sign
    m_gc, wgc, (ph_gc,) = _interp_crossings(logmag, w, [phase])
    pm = jnp.remainder(jnp.degrees(ph_gc), 360.0) - 180.0
    pm_m = jnp.where(m_gc, pm, jnp.inf)
    j = jnp.argmin(jnp.abs(pm_m))
    pm_sel = jnp.where(jnp.any(m_gc), pm_m[j], jnp.inf)
    wgc_sel = jnp.where(jnp.any(m_gc), wgc[j], jnp.nan)
    dm = jnp.where(jnp.any(m_gc), jnp.radians(pm_sel) / wgc_sel, jnp.inf)
    logS = -jnp.log(jnp.abs(1.0 + L))
    ms = jnp.exp(soft * jax.scipy.special.logsumexp(logS / soft))    # >= max, smooth
    return GridMargins(gm_db, pm_sel, dm, wgc_sel, ms, rho)


def margins_along(gains: Gains, rollout, params: Params, *, every: int = 10,
                  dt: float = 0.01, omega=None) -> dict:
    """`grid_margins` of both loops with the helicopter linearised at every `every`-th valid
    sample of a (single) `Rollout`: {"t": (k,), loop: GridMargins of (k,) arrays}."""
    t = np.asarray(rollout.t)
    idx = np.arange(0, len(t) - 1, every)
    idx = idx[np.asarray(rollout.valid_input)[idx]]
    x_h = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[idx], rollout.helicopter)
    sticks = (jnp.asarray(rollout.delta_coll)[idx], jnp.asarray(rollout.delta_roll)[idx])
    out = {"t": t[idx]}
    for loop in LOOPS:
        f = jax.jit(lambda x, s: _margins_at_samples(gains, loop, params, x, s, dt, omega))
        out[loop] = jax.tree_util.tree_map(np.asarray, f(x_h, sticks))
    return out


def _margins_at_samples(gains, loop, params, x_h, sticks, dt, omega):
    """`grid_margins` at each of a batch of linearisation points (x_h, sticks), by lax.map,
    not vmap: the discretisation (expm) and the spectral radius (eig) stay unbatched LAPACK
    calls (batched ones were seen to deadlock the CPU pool, `jaxemu.core.linsolve`)."""
    return jax.lax.map(lambda a: grid_margins(gains, loop, params, dt=dt, omega=omega,
                                              x_h=a[0], sticks=(a[1], a[2])),
                       (x_h, *sticks))
