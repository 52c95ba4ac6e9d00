"""Stick laws (docs/model.md sections 5 and 9): the plug point where the emulator's signals
become helicopter sticks, and the registry of the built-in laws.

The contract, for a built-in law and a user's alike: a pytree object (e.g. `jaxemu.component`)
with

    init(params, model) -> state
    step(state, obs: LawInput) -> (state, (delta_coll, delta_roll))

whose numbers are leaves (so `grad` reaches them) and whose state is carried in the rollout's
scan. The emulation layer (`jaxemu.emulation.layer`) forms the `LawInput` (reference sticks of
the selected inversion and reference, Eq. 10's emulator signals, Eq. 15's acceleration), calls
the law and clips its sticks. Optional attributes a law may declare:

    unit_scalings: bool  Eq. 10's signals unscaled (sigma = 1), as the `literal` law reads them
    closes_loop: bool    the law closes its loop on the helicopter (needed by track="position";
                         default True for a user's law)
    newrefs(obs)         its Eq. 15/16 references, recorded in the rollout (default: obs.ref_*)

`simulate(..., mode=...)` takes a registered name or a law object. The three built-in laws
are registered by `register_law`, exactly as a user's named law would be.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from ..core.components import check_finite, component, is_pytree_object
from ..core.params import Params
from .emulator import (EmulatorOutput, EmulatorState, Gains, advance_integral,
                       emulator_scalings, pid_init, pid_step)

__all__ = ["MODES", "check_mode", "LawInput", "PaperLaw", "LiteralLaw", "FeedbackLaw", "LawEntry", "LAWS",
           "register_law", "law_entry", "make_law", "default_gains", "check_law",
           "law_scalings", "law_closes_loop", "law_newrefs", "EmulatorInput", "emulator_step",
           "clip_sticks"]


class LawInput(NamedTuple):
    """What a stick law reads at step k (docs/model.md section 9)."""
    t: Any             # t_k [s]
    dt: Any            # step [s]
    x_s: Any           # SpacecraftState at t_k
    x_h: Any           # HelicopterState at t_k, as measured (sensor noise added)
    f1: Any            # this step's clipped thrusts [N]
    f2: Any
    ref_coll: Any      # reference sticks of the selected inversion and reference, before the
    ref_roll: Any      # D/D1 terms [rad]
    emu_coll: Any      # Eq. 10's emulator signals (scaled as the law says) [rad]
    emu_roll: Any
    d2z_s: Any = 0.0   # Eq. 15's spacecraft vertical acceleration [m/s^2, positive down]
    roll_target: Any = None   # the roll the helicopter should fly [rad]: phi_s, or with
                              # track="position" the thrust-vector roll plus the lateral PID's


@component
class _PIDLaw:
    """The PID of Eq. 11/12 on both channels with Eq. 15/16's D terms (`gains`: `Gains`)."""
    gains: Gains
    unit_scalings = False
    closes_loop = False

    def init(self, params: Params, model: Params):
        return (pid_init(), pid_init())

    def newrefs(self, obs: LawInput):
        """Eq. 15/16: delta_newref = delta_ref + D d2z_s/dt2, + D1 phi_s."""
        g = self.gains
        return obs.ref_coll + g.d * obs.d2z_s, obs.ref_roll + g.d1 * obs.x_s.phi

    def errors(self, obs: LawInput, new):
        return new[0] - obs.emu_coll, new[1] - obs.emu_roll

    def pids(self, state, obs: LawInput, new):
        g, (s_c, s_r) = self.gains, state
        e_coll, e_roll = self.errors(obs, new)
        u_c, s_c = pid_step(s_c, e_coll, g.k_coll, g.kd_coll, g.ki_coll, obs.dt)
        u_r, s_r = pid_step(s_r, e_roll, g.k_roll, g.kd_roll, g.ki_roll, obs.dt)
        return (s_c, s_r), (u_c, u_r)


@component
class PaperLaw(_PIDLaw):
    """`"paper"`: delta_emu + PID(delta_newref - delta_emu), Eq. 11/12 as a correction around
    the emulator's command [decision]; gains k_* [-], kd_* [s], ki_* [1/s]."""

    def step(self, state, obs: LawInput):
        state, (u_c, u_r) = self.pids(state, obs, self.newrefs(obs))
        return state, (obs.emu_coll + u_c, obs.emu_roll + u_r)


@component
class LiteralLaw(_PIDLaw):
    """`"literal"`: PID(delta_newref - delta_emu) word for word, Eq. 10 unscaled."""
    unit_scalings = True

    def step(self, state, obs: LawInput):
        return self.pids(state, obs, self.newrefs(obs))


@component
class FeedbackLaw(_PIDLaw):
    """`"feedback"` (model following): delta_newref + PID(h_s - h_h, phi_target - phi_h);
    k_coll [rad/m], kd_coll [rad s/m], ki_coll [rad/(m s)], roll gains [-], [s], [1/s]."""
    closes_loop = True

    def errors(self, obs: LawInput, new):
        target = obs.x_s.phi if obs.roll_target is None else obs.roll_target
        return obs.x_s.h - obs.x_h.h, target - obs.x_h.phi

    def step(self, state, obs: LawInput):
        new = self.newrefs(obs)
        state, (u_c, u_r) = self.pids(state, obs, new)
        return state, (new[0] + u_c, new[1] + u_r)


@dataclasses.dataclass(frozen=True)
class LawEntry:
    """A registered law: `make(gains)` builds it; `default_gains` its starting gains."""
    name: str
    make: Callable[[Gains], Any]
    default_gains: Gains


#: The registered stick laws by name (`register_law`).
LAWS: dict[str, LawEntry] = {}


def register_law(name: str, make: Callable[[Gains], Any], default: Gains) -> LawEntry:
    """Register a named law: `mode=name` then builds `make(gains)`."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a law's name must be a non-empty string, got {name!r}")
    LAWS[name] = LawEntry(name, make, Gains(*default))
    return LAWS[name]


def law_entry(mode: str) -> LawEntry:
    if not isinstance(mode, str) or mode not in LAWS:
        raise ValueError(f"mode must be one of {tuple(LAWS)} or a stick-law object with "
                         f"init(params, model) and step(state, obs), got {mode!r}")
    return LAWS[mode]


def default_gains(mode: str = "paper") -> Gains:
    """Starting gains per mode: `paper` is pure inversion (k_coll = k_roll = 1, others 0)."""
    return law_entry(mode).default_gains


def check_law(law, name: str = "mode"):
    """A law object, checked eagerly: init/step, a registered pytree, finite numbers."""
    if not (callable(getattr(law, "init", None)) and callable(getattr(law, "step", None))):
        raise TypeError(f"{name} must be one of {tuple(LAWS)} or a stick-law object with "
                        f"init(params, model) and step(state, obs), got {type(law).__name__}")
    if not is_pytree_object(law):
        raise TypeError(f"{name} {type(law).__name__} has init/step but is not a JAX pytree: "
                        "register it (jaxemu.component) so that its numbers are leaves")
    return check_finite(law, name)


def make_law(mode, gains: Gains | None):
    """The law object of `mode`: a registered name built with `gains` (checked `Gains`), or a
    law object as it is (its own numbers; `gains` unused)."""
    if isinstance(mode, str):
        if not isinstance(gains, Gains):
            hint = (" (3-D gains: they fly a 3-D scenario, jaxemu.Trajectory3D)"
                    if type(gains).__name__ == "Gains3D" else "")
            raise TypeError(f"gains must be a jaxemu.Gains, got {type(gains).__name__}{hint}")
        check_finite(gains, "gains")
        return law_entry(mode).make(gains)
    return check_law(mode)


def law_scalings(law, model: Params):
    """Eq. 10's (sigma_coll, sigma_roll) as `law` reads them."""
    return emulator_scalings(model, getattr(law, "unit_scalings", False))


def law_closes_loop(law) -> bool:
    return bool(getattr(law, "closes_loop", True))


def law_newrefs(law, obs: LawInput):
    f = getattr(law, "newrefs", None)
    return f(obs) if callable(f) else (obs.ref_coll, obs.ref_roll)


_DEFAULTS = {
    # Pure inversion (docs/model.md section 5): the helicopter gets delta_newref = delta_ref.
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



register_law("paper", PaperLaw, _DEFAULTS["paper"])
register_law("literal", LiteralLaw, _DEFAULTS["literal"])
register_law("feedback", FeedbackLaw, _DEFAULTS["feedback"])

#: The built-in stick laws' names (docs/model.md section 5), in their registration order.
MODES = tuple(LAWS)


def check_mode(mode) -> str:
    """A registered law's name, else ValueError."""
    return law_entry(mode).name


class EmulatorInput(NamedTuple):
    """What `emulator_step` reads at step k (the emulator alone, without the plants)."""
    coll_ref: Any   # delta_collref at t_k [rad]
    roll_ref: Any   # delta_rollref at t_k [rad]
    f1: Any         # clipped thrusts at t_k [N]
    f2: Any
    d2z_s: Any      # spacecraft vertical acceleration (Eq. 15) [m/s^2, positive down]
    h_s: Any        # spacecraft altitude [m] and roll [rad] (D1 term; feedback error)
    phi_s: Any
    h_h: Any        # helicopter altitude [m] and roll [rad] (feedback error)
    phi_h: Any
    phi_target: Any = None


class _Point(NamedTuple):
    h: Any
    phi: Any


def emulator_step(state, inputs: EmulatorInput, gains: Gains, model: Params, *, dt,
                  mode="paper", saturate: bool = True, plant: Params | None = None):
    """One step of the emulator alone, for a named law or a law object (docs/model.md section
    5): Eq. 10's signals, the law, the stick limits of `plant` (default `model`) and the double
    integral. State: (EmulatorState, law state) from `(emulator_init(), law.init(...))`, or a
    bare `emulator_init()` for a built-in law. Returns `(state_next, EmulatorOutput)`."""
    plant = model if plant is None else plant
    law = make_law(mode, gains)
    if isinstance(state, EmulatorState):
        state = (state, law.init(plant, model))
    integ, law_state = state
    s_coll, s_roll = law_scalings(law, model)
    obs = LawInput(0.0, dt, _Point(inputs.h_s, inputs.phi_s), _Point(inputs.h_h, inputs.phi_h),
                   inputs.f1, inputs.f2, inputs.coll_ref, inputs.roll_ref,
                   s_coll * (inputs.f1 + inputs.f2), s_roll * integ.i2, inputs.d2z_s,
                   inputs.phi_target)
    law_state, sticks = law.step(law_state, obs)
    out = clip_sticks(sticks, obs, law, plant, saturate)
    return (advance_integral(integ, inputs.f1 - inputs.f2, dt), law_state), out


def clip_sticks(sticks, obs: LawInput, law, plant: Params, saturate: bool) -> EmulatorOutput:
    """The law's sticks clipped to the helicopter's limits (docs/model.md section 5), with the
    signals the rollout records."""
    coll, roll = sticks
    if saturate:
        coll_c = jnp.clip(coll, plant.coll_min, plant.coll_max)
        roll_c = jnp.clip(roll, plant.roll_min, plant.roll_max)
        excess = jnp.abs(coll - coll_c) + jnp.abs(roll - roll_c)
        sat = (coll_c != coll) | (roll_c != roll)
        coll, roll = coll_c, roll_c
    else:
        sat = jnp.zeros(jnp.shape(coll), bool)
        excess = 0.0 * coll
    new_c, new_r = law_newrefs(law, obs)
    return EmulatorOutput(coll, roll, obs.emu_coll, obs.emu_roll, new_c, new_r, sat, excess,
                          obs.ref_coll, obs.ref_roll)
