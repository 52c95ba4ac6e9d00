"""Synthetic flight logs: a stabilising pilot holds the helicopter in hover while a
documented excitation is added to the sticks (for tests, the tutorial, and for designing an
excitation before flying). The helicopter of docs/model.md section 3 is integrated between samples
with RK4 sub-steps of at most dt (docs/model.md section 12), the sticks held from one sample to the next.

Pilot (from the true state, at each sample): altitude hold
    delta_coll = trim + k (h0 - h) - kd v + ki int (h0 - h),   k, kd, ki = 0.05, 0.04, 0.01
and lateral/roll hold
    phi_ref = -0.02 y - 0.05 v_y,   delta_roll = 1.0 (phi_ref - phi) - 0.2 p
Excitation (`Excitation`): on the collective a PRBS (+-coll_prbs, a random sign every
coll_bit seconds) plus a logarithmic chirp from chirp_f0 to chirp_f1 Hz (amplitude
chirp_amp); on the roll stick a PRBS (+-roll_prbs every roll_bit seconds). The log holds the
sticks and the states sampled at the log's times, with Gaussian noise on z, phi, y (and
theta0, with the phi sigma, when logged).
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..io.flightlog import FlightLog
from ..plants.helicopter import (HelicopterState, Sticks, helicopter_dynamics, helicopter_init,
                                 trim_stick)
from ..core.integrate import rk4_step
from ..core.params import Params

__all__ = ["Excitation", "synthesize_flight", "log_times", "hold_intervals", "held_step"]


@dataclasses.dataclass(frozen=True)
class Excitation:
    """Amplitudes [rad], bit periods [s] and the chirp band [Hz] of the excitation."""
    coll_prbs: float = 0.015
    coll_bit: float = 0.4
    chirp_amp: float = 0.01
    chirp_f0: float = 0.1
    chirp_f1: float = 5.0
    roll_prbs: float = 0.01
    roll_bit: float = 0.3

    def sticks(self, t, key):
        """(collective, roll) excitation at the times t (NumPy arrays)."""
        T = max(float(t[-1]), 1e-9)
        k1, k2 = jax.random.split(key)
        nc, nr = int(T / self.coll_bit) + 2, int(T / self.roll_bit) + 2
        bc = np.asarray(jax.random.rademacher(k1, (nc,), jnp.float32), float)
        br = np.asarray(jax.random.rademacher(k2, (nr,), jnp.float32), float)
        coll = self.coll_prbs * bc[(t / self.coll_bit).astype(int)]
        r = math.log(self.chirp_f1 / self.chirp_f0)
        phase = 2 * math.pi * self.chirp_f0 * T / r * (np.exp(t / T * r) - 1)
        coll = coll + self.chirp_amp * np.sin(phase)
        roll = self.roll_prbs * br[(t / self.roll_bit).astype(int)]
        return coll, roll


def log_times(seconds: float, rate: float, jitter: float = 0.0, key=None):
    """Sample times 0, 1/rate, ... up to `seconds`; with `jitter` in [0, 0.45), each inner
    time moves uniformly by up to jitter/rate (a non-uniform time base)."""
    n = int(round(seconds * rate)) + 1
    t = np.arange(n) / rate
    if jitter:
        if not 0 <= jitter < 0.45:
            raise ValueError(f"jitter must be in [0, 0.45), got {jitter}")
        u = np.asarray(jax.random.uniform(key, (n,), jnp.float32, -1, 1), float)
        t[1:-1] += jitter * u[1:-1] / rate
    return t


def hold_intervals(t, dt: float):
    """(sub-steps M, per-interval sub-step lengths (N-1, M)): each interval [t_k, t_k+1]
    split into m_k = ceil((t_k+1 - t_k)/dt) equal RK4 sub-steps, padded with zero-length
    ones to the largest M (a zero step leaves the state unchanged)."""
    d = np.diff(np.asarray(t, float))
    m = np.maximum(np.ceil(d / dt - 1e-9).astype(int), 1)
    M = int(m.max())
    h = np.where(np.arange(M)[None, :] < m[:, None], (d / m)[:, None], 0.0)
    return M, h


def held_step(x, u: Sticks, params: Params, hk):
    """The helicopter state after one interval with the sticks `u` held: RK4 sub-steps of the
    lengths `hk` (one row of `hold_intervals`' h; a zero-length step leaves the state
    unchanged) as one inner scan, so a program holds one RK4 body, not one per sub-step."""
    return jax.lax.scan(lambda xj, hj: (rk4_step(helicopter_dynamics, xj, u, params, hj), None),
                        x, hk)[0]


def synthesize_flight(params: Params, *, seconds: float = 60.0, rate: float = 50.0, key=None,
                      noise_z: float = 0.02, noise_phi: float = 0.002, noise_y: float = 0.02,
                      theta0: bool = False, jitter: float = 0.0, h0: float = 50.0,
                      dt: float = 0.01, excitation: Excitation = Excitation(),
                      name: str = "synthetic") -> FlightLog:
    """A flight log of `params`' helicopter under the hover-hold pilot and the excitation
    (module docstring), float64. `key`: the explicit PRNG key of the excitation, the jitter
    and the noise (default PRNGKey(0))."""
    key = jax.random.PRNGKey(0) if key is None else key
    k_ex, k_t, k_n = jax.random.split(key, 3)
    with jax.enable_x64(True):
        t = log_times(seconds, rate, jitter, k_t)
        ex_c, ex_r = excitation.sticks(t, k_ex)
        _, h = hold_intervals(t, dt)
        trim = float(trim_stick(params))

        def sample(carry, inp):
            x, integ = carry
            e_c, e_r, hk = inp
            e = h0 - x.h
            coll = trim + 0.05 * e - 0.04 * x.v + 0.01 * integ + e_c
            phi_ref = -0.02 * x.y - 0.05 * x.v_y
            roll = 1.0 * (phi_ref - x.phi) - 0.2 * x.p + e_r
            u = Sticks(coll, roll)
            xn = held_step(x, u, params, hk)
            return (xn, integ + e * jnp.sum(hk)), (x, coll, roll)

        x0 = helicopter_init(jnp.asarray(h0), jnp.asarray(0.0), params)
        inp = (jnp.asarray(ex_c[:-1]), jnp.asarray(ex_r[:-1]), jnp.asarray(h))
        (xl, integ), (xs, coll, roll) = jax.lax.scan(sample, (x0, jnp.zeros(())), inp)
        # the last sample: its state, and the stick the pilot would apply there
        e = h0 - xl.h
        c_last = trim + 0.05 * e - 0.04 * xl.v + 0.01 * integ + ex_c[-1]
        r_last = (-0.02 * xl.y - 0.05 * xl.v_y - xl.phi) - 0.2 * xl.p + ex_r[-1]
        states = HelicopterState(*(np.append(np.asarray(a), float(b)) for a, b in zip(xs, xl)))
        coll = np.append(np.asarray(coll), float(c_last))
        roll = np.append(np.asarray(roll), float(r_last))
        noise = np.asarray(jax.random.normal(k_n, (4, len(t))), float)
    return FlightLog(
        t=t, coll=coll, roll=roll, z=-states.h + noise_z * noise[0],
        phi=states.phi + noise_phi * noise[1], y=states.y + noise_y * noise[2],
        theta0=(states.theta0 + noise_phi * noise[3]) if theta0 else np.full(len(t), np.nan),
        name=name)
