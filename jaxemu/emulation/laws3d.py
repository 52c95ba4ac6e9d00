"""Stick laws in three dimensions (docs/model.md section 14): the gains, the law input and the
three built-in laws flown on all four sticks, and the registry a user's 3-D law joins.

The contract is the planar one (`jaxemu.emulation.laws`) with four channels: a pytree object
with

    init(params, model) -> state
    step(state, obs: LawInput3D) -> (state, (delta_coll, delta_roll, delta_pitch, delta_yaw))

Channel by channel (section 14), with the PID of Eq. 11/12 (`emulator.pid_step`):

    paper     delta_emu + PID(delta_newref - delta_emu)
    literal   PID(delta_newref - delta_emu), Eq. 10's signals unscaled (every sigma 1)
    feedback  delta_newref + PID(e), e = (h_s - h_h, phi_s - phi_h, theta_s - theta_h,
              psi_s - psi_h)

    delta_coll_newref  = delta_collref + D d2z_s/dt2
    delta_roll_newref  = delta_rollref + D1 phi_s
    delta_pitch_newref = delta_pitchref + D2 theta_s
    delta_yaw_newref   = delta_yawref
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..core.components import check_finite, component
from ..core.params import Params
from .emulator import pid_init, pid_step
from .laws import check_law

__all__ = ["Gains3D", "LawInput3D", "EmulatorOutput3D", "PaperLaw3D", "LiteralLaw3D",
           "FeedbackLaw3D", "LAWS3D", "register_law_3d", "default_gains_3d", "make_law_3d",
           "emulator_scalings_3d", "clip_sticks_3d", "CHANNELS"]

#: The four channels, in the order of the sticks.
CHANNELS = ("coll", "roll", "pitch", "yaw")


class Gains3D(NamedTuple):
    """Emulator gains of the four channels (section 14): the PID of each channel and the
    D, D1, D2 terms of the new references. Units per channel as the planar `Gains` (the
    error's unit depends on the law: `feedback` k_coll [rad/m], k_roll, k_pitch, k_yaw [-];
    `paper` all k [-], kd [s], ki [1/s]); d [rad s^2/m], d1, d2 [-]."""

    k_coll: Any
    kd_coll: Any
    ki_coll: Any
    k_roll: Any
    kd_roll: Any
    ki_roll: Any
    k_pitch: Any
    kd_pitch: Any
    ki_pitch: Any
    k_yaw: Any
    kd_yaw: Any
    ki_yaw: Any
    d: Any
    d1: Any
    d2: Any

    def channel(self, i: int):
        """(k, kd, ki) of channel i (`CHANNELS`)."""
        return self[3 * i], self[3 * i + 1], self[3 * i + 2]


class LawInput3D(NamedTuple):
    """What a 3-D stick law reads at step k (section 14)."""
    t: Any             # t_k [s]
    dt: Any            # step [s]
    x_s: Any           # SpacecraftState3D at t_k
    x_h: Any           # HelicopterState3D at t_k, as measured
    f1: Any            # this step's clipped thrusts [N] and yaw torque [N m]
    f2: Any
    f3: Any
    f4: Any
    n_yaw: Any
    ref_coll: Any      # reference sticks of the selected inversion and reference [rad]
    ref_roll: Any
    ref_pitch: Any
    ref_yaw: Any
    emu_coll: Any      # Eq. 10's emulator signals, per channel (scaled as the law says) [rad]
    emu_roll: Any
    emu_pitch: Any
    emu_yaw: Any
    d2z_s: Any = 0.0   # the spacecraft's vertical acceleration [m/s^2, positive down]
    roll_target: Any = None    # the roll / pitch the helicopter should fly [rad]: None for
    pitch_target: Any = None   # phi_s, theta_s; with track="position" the thrust vector's plus
                               # the lateral PID's corrections

    @property
    def refs(self):
        return self.ref_coll, self.ref_roll, self.ref_pitch, self.ref_yaw

    @property
    def emus(self):
        return self.emu_coll, self.emu_roll, self.emu_pitch, self.emu_yaw


class EmulatorOutput3D(NamedTuple):
    """The sticks applied at step k and the signals the rollout records."""
    sticks: Any       # (coll, roll, pitch, yaw) applied (after saturation) [rad]
    emus: Any         # Eq. 10's signals per channel [rad]
    newrefs: Any      # the new references (D terms added) per channel [rad]
    refs: Any         # the reference sticks it was given [rad]
    saturated: Any    # a stick was clipped at this step
    excess: Any       # |command - applied| summed over the four sticks [rad]


def emulator_scalings_3d(model: Params, unit: bool = False):
    """(sigma_coll [rad/N], sigma_roll, sigma_pitch [rad/(N s^2)], sigma_yaw [rad/(N m s^2)])
    of section 14; all 1 when `unit` (the `literal` law)."""
    if unit:
        return 1.0, 1.0, 1.0, 1.0
    return (model.theta_hover / (model.m_s * model.g_s), model.arm / model.ixx_s,
            model.arm / model.iyy_s, 1.0 / model.izz_s)


@component
class _PIDLaw3D:
    """The PID of Eq. 11/12 on the four channels with section 14's D terms."""
    gains: Gains3D
    unit_scalings = False
    closes_loop = False

    def init(self, params: Params, model: Params):
        return tuple(pid_init() for _ in CHANNELS)

    def newrefs(self, obs: LawInput3D):
        g = self.gains
        return (obs.ref_coll + g.d * obs.d2z_s, obs.ref_roll + g.d1 * obs.x_s.phi,
                obs.ref_pitch + g.d2 * obs.x_s.theta, obs.ref_yaw)

    def errors(self, obs: LawInput3D, new):
        return tuple(n - e for n, e in zip(new, obs.emus))

    def pids(self, state, obs: LawInput3D, new):
        out = [pid_step(s, e, *self.gains.channel(i), obs.dt)
               for i, (s, e) in enumerate(zip(state, self.errors(obs, new)))]
        return tuple(o[1] for o in out), tuple(o[0] for o in out)


@component
class PaperLaw3D(_PIDLaw3D):
    """`"paper"` in 3-D: delta_emu + PID(delta_newref - delta_emu) on every channel."""

    def step(self, state, obs: LawInput3D):
        state, u = self.pids(state, obs, self.newrefs(obs))
        return state, tuple(e + c for e, c in zip(obs.emus, u))


@component
class LiteralLaw3D(_PIDLaw3D):
    """`"literal"` in 3-D: PID(delta_newref - delta_emu), Eq. 10 unscaled."""
    unit_scalings = True

    def step(self, state, obs: LawInput3D):
        return self.pids(state, obs, self.newrefs(obs))


@component
class FeedbackLaw3D(_PIDLaw3D):
    """`"feedback"` in 3-D: delta_newref + PID(h_s - h_h, phi_s - phi_h, theta_s - theta_h,
    psi_s - psi_h) (h = -z); the roll and pitch targets replace phi_s, theta_s when given
    (`LawInput3D.roll_target`, `pitch_target`: track="position")."""
    closes_loop = True

    def errors(self, obs: LawInput3D, new):
        s, h = obs.x_s, obs.x_h
        roll = s.phi if obs.roll_target is None else obs.roll_target
        pitch = s.theta if obs.pitch_target is None else obs.pitch_target
        return h.z - s.z, roll - h.phi, pitch - h.theta, s.psi - h.psi

    def step(self, state, obs: LawInput3D):
        new = self.newrefs(obs)
        state, u = self.pids(state, obs, new)
        return state, tuple(n + c for n, c in zip(new, u))


@dataclasses.dataclass(frozen=True)
class LawEntry3D:
    name: str
    make: Callable[[Gains3D], Any]
    default_gains: Gains3D


#: The registered 3-D stick laws by name (`register_law_3d`).
LAWS3D: dict[str, LawEntry3D] = {}


def register_law_3d(name: str, make: Callable[[Gains3D], Any], default) -> LawEntry3D:
    """Register a named 3-D law: `mode=name` with a 3-D scenario builds `make(gains)`."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a law's name must be a non-empty string, got {name!r}")
    LAWS3D[name] = LawEntry3D(name, make, Gains3D(*default))
    return LAWS3D[name]


def _entry(mode):
    if not isinstance(mode, str) or mode not in LAWS3D:
        raise ValueError(f"mode must be one of {tuple(LAWS3D)} (3-D stick laws) or a stick-law "
                         f"object, got {mode!r}")
    return LAWS3D[mode]


def default_gains_3d(mode: str = "paper") -> Gains3D:
    """Starting gains per mode (section 14): `paper` is pure inversion (every proportional
    gain 1, the rest 0)."""
    return _entry(mode).default_gains


def make_law_3d(mode, gains):
    """The 3-D law object of `mode` built with `gains` (a checked `Gains3D`), or a law object
    as it is. Planar `Gains` are refused with a message naming the dimension."""
    if isinstance(mode, str):
        entry = _entry(mode)
        if not isinstance(gains, Gains3D):
            raise TypeError(f"a 3-D scenario needs jaxemu.Gains3D (15 fields, section 14), got "
                            f"{type(gains).__name__}"
                            + (" (planar gains)" if type(gains).__name__ == "Gains" else ""))
        check_finite(gains, "gains")
        return entry.make(gains)
    return check_law(mode)


def clip_sticks_3d(sticks, obs: LawInput3D, law, plant: Params,
                   saturate: bool) -> EmulatorOutput3D:
    """The law's four sticks clipped to the helicopter's limits (sections 5 and 14)."""
    sticks = tuple(sticks)
    if len(sticks) != 4:
        raise ValueError(f"a 3-D stick law returns four sticks (coll, roll, pitch, yaw), got "
                         f"{len(sticks)}")
    if saturate:
        lims = ((plant.coll_min, plant.coll_max), (plant.roll_min, plant.roll_max),
                (plant.pitch_min, plant.pitch_max), (plant.yaw_min, plant.yaw_max))
        applied = tuple(jnp.clip(s, lo, hi) for s, (lo, hi) in zip(sticks, lims))
        excess = sum(jnp.abs(s - a) for s, a in zip(sticks, applied))
        sat = (applied[0] != sticks[0]) | (applied[1] != sticks[1]) \
            | (applied[2] != sticks[2]) | (applied[3] != sticks[3])
    else:
        applied, excess = sticks, 0.0 * sticks[0]
        sat = jnp.zeros(jnp.shape(sticks[0]), bool)
    f = getattr(law, "newrefs", None)
    new = f(obs) if callable(f) else obs.refs
    return EmulatorOutput3D(applied, obs.emus, tuple(new), obs.refs, sat, excess)


_DEFAULTS_3D = {
    "paper": Gains3D(1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    # Word for word with Eq. 10 unscaled, as the planar literal law (paper preset): k_coll =
    # -theta_hover/(m_s g_s); kd_roll = -(k13/k12) arm/ixx_s, kd_pitch = -(k15/k14) arm/iyy_s,
    # kd_yaw = -(k17/k16)/izz_s: d(I2)/dt = I1 becomes the stick that gives the helicopter the
    # spacecraft's body rate in steady state.
    "literal": Gains3D(-3.162913327324264e-05, 0.0, 0.0, 0.0, -4.465116279069767e-04, 0.0,
                       0.0, -3.75e-04, 0.0, 0.0, -2.5e-04, 0.0, 0.0, 0.0, 0.0),
    # Model following, the planar feedback gains on heave and roll; pitch (64/(s(s+6))) and
    # yaw (40/(s(s+4))) get the roll channel's PID: crossovers near k14 kd = 13 and k16 kd = 8
    # rad/s, zeros at 0.5 / 2.5 rad/s.
    "feedback": Gains3D(0.1, 0.04, 0.05, 1.0, 0.2, 0.5, 1.0, 0.2, 0.5, 1.0, 0.2, 0.5, 0.0,
                        0.0, 0.0),
}

register_law_3d("paper", PaperLaw3D, _DEFAULTS_3D["paper"])
register_law_3d("literal", LiteralLaw3D, _DEFAULTS_3D["literal"])
register_law_3d("feedback", FeedbackLaw3D, _DEFAULTS_3D["feedback"])
