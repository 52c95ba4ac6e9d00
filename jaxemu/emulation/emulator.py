"""The emulator's signals (docs/model.md section 5): the gains, Eq. 10's emulator commands with
their double integral, and the discrete PID of Eq. 11/12 that the stick laws
(`jaxemu.emulation.laws`) are built from.

The emulator turns the spacecraft's thrusts into helicopter sticks. Its constants come from a
`model` (a `Params`, by default the plants' own set): Monte-Carlo perturbs the plants and keeps
the model nominal, so model error shows up as emulation error.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp

from ..core.params import Params

__all__ = ["Gains", "emulator_scalings", "PIDState", "pid_init", "pid_step", "EmulatorState",
           "EmulatorOutput", "emulator_init", "advance_integral"]


class Gains(NamedTuple):
    """Emulator gains: PID of Eq. 11 (collective), Eq. 12 (roll), D of Eq. 15, D1 of Eq. 16.

    Units depend on the mode's error signal (docs/model.md section 5). `paper`: the error is in stick
    radians, so k_* are [-], kd_* [s], ki_* [1/s]. `feedback`: the error is in metres (coll)
    and radians (roll): k_coll [rad/m], kd_coll [rad s/m], ki_coll [rad/(m s)], k_roll [-],
    kd_roll [s], ki_roll [1/s]. `literal`: the error mixes stick radians and newtons (N s^2 for
    roll), so the gains carry the inverse units. d [rad s^2/m] (per m/s^2 of d2z_s/dt2, which is
    positive down), d1 [-] (stick rad per rad of spacecraft roll).
    """

    k_coll: Any
    kd_coll: Any
    ki_coll: Any
    k_roll: Any
    kd_roll: Any
    ki_roll: Any
    d: Any
    d1: Any


def emulator_scalings(model: Params, unit: bool = False):
    """(sigma_coll [rad/N], sigma_roll [rad/(N s^2)]) of Eq. 10; both 1 when `unit` (the
    `literal` law's unscaled Eq. 10)."""
    if unit:
        return 1.0, 1.0
    return model.theta_hover / (model.m_s * model.g_s), model.arm / model.ixx_s


class PIDState(NamedTuple):
    integral: Any   # I_{k-1} = sum of e dt [error unit * s]
    e_prev: Any     # e_{k-1}
    started: Any    # False before step 0 (then e_{-1} = e_0: no derivative kick)


class EmulatorState(NamedTuple):
    """Eq. 10's double integral of the roll thrust difference, thrusts of steps 0..k-1."""
    i1: Any          # int_0^t (F1 - F2) [N s]
    i2: Any          # int_0^t int_0^tau (F1 - F2) [N s^2]


class EmulatorOutput(NamedTuple):
    coll: Any         # applied collective stick [rad] (after saturation)
    roll: Any         # applied roll cyclic [rad]
    coll_emu: Any     # Eq. 10 emulator command sigma_coll (F1 + F2)
    roll_emu: Any     # Eq. 10 sigma_roll * double integral
    coll_newref: Any  # Eq. 15 (a law without D terms: the reference stick)
    roll_newref: Any  # Eq. 16
    saturated: Any    # True when a stick was clipped at this step
    excess: Any       # |command - applied| summed over both sticks [rad] (0 when not clipped)
    coll_ref: Any = None   # the reference sticks it was given [rad]
    roll_ref: Any = None
    estimate_bound: Any = None   # an adaptation estimate is held at its bound (adapt)


def pid_init(like=0.0) -> PIDState:
    """A PID before step 0, zeros shaped and typed like `like` (float)."""
    z = 0.0 * jnp.asarray(like, dtype=jnp.result_type(float))
    return PIDState(z, z, jnp.zeros(jnp.shape(z), bool))


def emulator_init(like=0.0) -> EmulatorState:
    z = 0.0 * jnp.asarray(like, dtype=jnp.result_type(float))
    return EmulatorState(z, z)


def pid_step(state: PIDState, e, kp, kd, ki, dt):
    """Eq. 11/12 discretised: u = Kp e + Kd (e_k - e_{k-1})/dt + Ki I_k, I_k = I_{k-1} + e_k dt."""
    de = jnp.where(state.started, e - state.e_prev, 0.0)
    integral = state.integral + e * dt
    u = kp * e + kd * de / dt + ki * integral
    return u, PIDState(integral, e, jnp.ones_like(state.started))


def advance_integral(state: EmulatorState, u, dt) -> EmulatorState:
    """The double integral advanced exactly for the held thrust difference u = F1 - F2 after
    the sticks are formed (docs/model.md section 6): I2 += I1 dt + u dt^2 / 2, then I1 += u dt."""
    return EmulatorState(state.i1 + u * dt, state.i2 + state.i1 * dt + u * dt**2 / 2)
