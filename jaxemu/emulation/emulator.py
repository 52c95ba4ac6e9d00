"""The emulation layer: Eq. 10 (with its double integral), inverse reference sticks, Eq. 15/16,
the discrete PID of Eq. 11/12, and the three stick laws of SPEC section 5.

The emulator turns the spacecraft's thrusts into helicopter sticks. Its constants come from a
`model` (a `Params`, by default the plants' own set): Monte-Carlo perturbs the plants and keeps
the model nominal, so model error shows up as emulation error.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core.options import MODES, check_mode
from ..core.params import Params

__all__ = ["Gains", "default_gains", "emulator_scalings", "PIDState", "EmulatorState",
           "EmulatorInput", "EmulatorOutput", "emulator_init", "emulator_step"]


class Gains(NamedTuple):
    """Emulator gains: PID of Eq. 11 (collective), Eq. 12 (roll), D of Eq. 15, D1 of Eq. 16.

    Units depend on the mode's error signal (SPEC section 5). `paper`: the error is in stick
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


_DEFAULTS = {
    # Pure inversion (SPEC section 5): the helicopter gets delta_newref = delta_ref.
    "paper": Gains(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0),
    # Eq. 11/12 word for word: the helicopter gets PID(delta_ref - (F1 + F2), delta_rollref -
    # I2) with Eq. 10 unscaled. With the paper preset's constants: k_coll = -theta_hover /
    # (m_s g_s) maps the thrust sum to the hover collective (stick = sigma_coll (F1 + F2) -
    # sigma_coll delta_ref); kd_roll = -(k13 / k12) arm / ixx_s turns d(I2)/dt = I1 into the
    # roll stick that gives the helicopter the spacecraft's roll rate (Eq. 9 in steady state).
    # Nothing in this law sees the helicopter's state or its drag: see the README.
    "literal": Gains(-3.162913327324264e-05, 0.0, 0.0, 0.0, -4.465116279069767e-04, 0.0, 0.0,
                     0.0),
    # Model following: delta_newref + PID(h_s - h_h), PID(phi_s - phi_h). Hand-set on the
    # Eq. 8/9 linear models: height loop 117 (kd s^2 + kp s + ki) / (s^2 (s + 0.68)) crosses
    # over near 117 kd = 4.7 rad/s (actuator phase there ~ -26 deg); roll loop zeros at
    # 0.5 / 2.5 rad/s, crossover ~ k12 kd = 17 rad/s, far below the 314 rad/s Nyquist rate.
    "feedback": Gains(0.1, 0.04, 0.05, 1.0, 0.2, 0.5, 0.0, 0.0),
}


def default_gains(mode: str = "paper") -> Gains:
    """Starting gains per mode: `paper` is pure inversion (k_coll = k_roll = 1, others 0)."""
    return _DEFAULTS[check_mode(mode)]


def emulator_scalings(model: Params, mode: str):
    """(sigma_coll [rad/N], sigma_roll [rad/(N s^2)]) of Eq. 10; both 1 in `literal` mode."""
    if mode == "literal":
        return 1.0, 1.0
    return model.theta_hover / (model.m_s * model.g_s), model.arm / model.ixx_s


class PIDState(NamedTuple):
    integral: Any   # I_{k-1} = sum of e dt [error unit * s]
    e_prev: Any     # e_{k-1}
    started: Any    # False before step 0 (then e_{-1} = e_0: no derivative kick)


class EmulatorState(NamedTuple):
    i1: Any          # int_0^t (F1 - F2) [N s], thrusts of steps 0..k-1
    i2: Any          # int_0^t int_0^tau (F1 - F2) [N s^2]
    coll: PIDState
    roll: PIDState


class EmulatorInput(NamedTuple):
    """What the emulator reads at step k."""
    coll_ref: Any   # delta_collref at t_k [rad] (reference_sticks)
    roll_ref: Any   # delta_rollref at t_k [rad]
    f1: Any         # clipped thrusts at t_k [N]
    f2: Any
    d2z_s: Any      # spacecraft vertical acceleration (Eq. 15) [m/s^2, positive down]
    h_s: Any        # spacecraft altitude [m] and roll [rad] (D1 term; feedback error)
    phi_s: Any
    h_h: Any        # helicopter altitude [m] and roll [rad] (feedback error)
    phi_h: Any
    phi_target: Any = None   # the roll the feedback law makes the helicopter fly [rad]
                             # (default phi_s; track="position": its thrust-vector roll)


class EmulatorOutput(NamedTuple):
    coll: Any         # applied collective stick [rad] (after saturation)
    roll: Any         # applied roll cyclic [rad]
    coll_emu: Any     # Eq. 10 emulator command sigma_coll (F1 + F2)
    roll_emu: Any     # Eq. 10 sigma_roll * double integral
    coll_newref: Any  # Eq. 15
    roll_newref: Any  # Eq. 16
    saturated: Any    # True when a stick was clipped at this step
    excess: Any       # |command - applied| summed over both sticks [rad] (0 when not clipped)
    coll_ref: Any = None   # the reference sticks it was given [rad]
    roll_ref: Any = None
    estimate_bound: Any = None   # an adaptation estimate is held at its bound (adapt)


def emulator_init(like=0.0) -> EmulatorState:
    z = 0.0 * jnp.asarray(like, dtype=jnp.result_type(float))
    pid = PIDState(z, z, jnp.zeros(jnp.shape(z), bool))
    return EmulatorState(z, z, pid, pid)


def pid_step(state: PIDState, e, kp, kd, ki, dt):
    """Eq. 11/12 discretised: u = Kp e + Kd (e_k - e_{k-1})/dt + Ki I_k, I_k = I_{k-1} + e_k dt."""
    de = jnp.where(state.started, e - state.e_prev, 0.0)
    integral = state.integral + e * dt
    u = kp * e + kd * de / dt + ki * integral
    return u, PIDState(integral, e, jnp.ones_like(state.started))


def emulator_step(state: EmulatorState, inputs: EmulatorInput, gains: Gains, model: Params, *,
                  dt, mode: str = "paper", saturate: bool = True, plant: Params | None = None):
    """Scan body of the emulation layer at step k. Returns `(state_next, EmulatorOutput)`.

    Stick limits come from `plant` (the helicopter's own sticks; default `model`). The double
    integral advances exactly for the held thrust difference u = F1 - F2 after the sticks
    are formed (SPEC section 6): I2 += I1 dt + u dt^2 / 2, then I1 += u dt.
    """
    check_mode(mode)
    plant = model if plant is None else plant
    g = gains
    s_coll, s_roll = emulator_scalings(model, mode)
    coll_emu = s_coll * (inputs.f1 + inputs.f2)
    roll_emu = s_roll * state.i2
    coll_new = inputs.coll_ref + g.d * inputs.d2z_s
    roll_new = inputs.roll_ref + g.d1 * inputs.phi_s
    if mode == "feedback":
        target = inputs.phi_s if inputs.phi_target is None else inputs.phi_target
        e_coll, e_roll = inputs.h_s - inputs.h_h, target - inputs.phi_h
    else:
        e_coll, e_roll = coll_new - coll_emu, roll_new - roll_emu
    u_coll, pid_coll = pid_step(state.coll, e_coll, g.k_coll, g.kd_coll, g.ki_coll, dt)
    u_roll, pid_roll = pid_step(state.roll, e_roll, g.k_roll, g.kd_roll, g.ki_roll, dt)
    if mode == "paper":
        coll, roll = coll_emu + u_coll, roll_emu + u_roll
    elif mode == "literal":
        coll, roll = u_coll, u_roll
    else:
        coll, roll = coll_new + u_coll, roll_new + u_roll
    if saturate:
        coll_c = jnp.clip(coll, plant.coll_min, plant.coll_max)
        roll_c = jnp.clip(roll, plant.roll_min, plant.roll_max)
        excess = jnp.abs(coll - coll_c) + jnp.abs(roll - roll_c)
        sat = (coll_c != coll) | (roll_c != roll)
        coll, roll = coll_c, roll_c
    else:
        sat = jnp.zeros(jnp.shape(coll), bool)
        excess = 0.0 * coll
    u = inputs.f1 - inputs.f2
    new = EmulatorState(state.i1 + u * dt, state.i2 + state.i1 * dt + u * dt**2 / 2,
                        pid_coll, pid_roll)
    return new, EmulatorOutput(coll, roll, coll_emu, roll_emu, coll_new, roll_new, sat, excess,
                               inputs.coll_ref, inputs.roll_ref)
