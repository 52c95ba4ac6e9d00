"""Physical constants of both plants and their presets (docs/model.md section 8).

`Params` is a frozen dataclass registered as a JAX pytree: every constant is a leaf, so
`vmap` over a batch of `Params` is Monte-Carlo over model uncertainty and `grad` with respect
to `Params` gives parameter sensitivities. Validation happens in the presets and in
`validate_params`, never in the constructor (JAX rebuilds pytrees with tracers and sentinels).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .components import is_concrete, register_pytree_dataclass

__all__ = ["Params", "paper_params", "mars_params", "validate_params", "is_concrete"]


@register_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Params:
    """Constants of the spacecraft and helicopter plants (docs/model.md section 8). SI units, radians.

    Spacecraft (Eq. 4-6):
      g_s [m/s^2] gravity at the spacecraft; m_s [kg] mass; ixx_s [kg m^2] roll inertia;
      arm [m] thruster moment arm (alpha = +arm, beta = -arm, Eq. 5);
      k_z [1/s] outer height gain (Figure 2's k); k_w [1/s] vertical-velocity gain (K1);
      k_phi [1/s] roll gain (K3); k_p [1/s] roll-rate gain (K2);
      feedforward [-] 1: reference-rate feed-forward in Eq. 6, 0: pure cascade;
      f_min, f_max [N] per-thruster limits (may be -inf / +inf).
    Helicopter (Eq. 7-9):
      g_h [m/s^2] gravity; m_h [kg] mass; k_nl [N] rotor constant K_non-linear;
      c_atm [-] the paper's C ("atmospheric uncertainty");
      act_a1 [1/s], act_a0 [1/s^2], act_b0 [1/s^2] collective actuator
        theta0'' + act_a1 theta0' + act_a0 theta0 = act_b0 delta_coll;
      z_w [1/s] heave damping; y_v [1/s] lateral damping;
      k12 [1/s^2 per rad] roll-cyclic effectiveness; k13 [1/s] roll damping;
      coll_min, coll_max, roll_min, roll_max [rad] stick limits.
    Three-dimensional plants (docs/model.md section 14; the planar model ignores them):
      iyy_s, izz_s [kg m^2] spacecraft pitch and yaw inertia; k_theta [1/s] pitch gain;
      k_q [1/s] pitch-rate gain; k_psi [1/s] yaw gain; k_r [1/s] yaw-rate gain;
      n_max [N m] reaction-control yaw torque limit (may be +inf);
      k14 [1/s^2 per rad] pitch-cyclic effectiveness; k15 [1/s] pitch damping;
      k16 [1/s^2 per rad] tail-rotor (yaw) effectiveness; k17 [1/s] yaw damping;
      k_qz [rad/s^2 per N] main-rotor torque reaction on yaw; x_u [1/s] longitudinal damping;
      pitch_min, pitch_max, yaw_min, yaw_max [rad] stick limits.
    """

    g_s: Any = 9.81
    m_s: Any = 350.0
    ixx_s: Any = 250.0
    arm: Any = 1.2
    k_z: Any = 1.0
    k_w: Any = 4.0
    k_phi: Any = 2.0
    k_p: Any = 8.0
    feedforward: Any = 1.0
    f_min: Any = -math.inf
    f_max: Any = math.inf
    g_h: Any = 9.81
    m_h: Any = 15.0
    k_nl: Any = 3.0 * 15.0 * 117.0 / 60.6**3
    c_atm: Any = 60.6
    act_a1: Any = 21.0
    act_a0: Any = 225.0
    act_b0: Any = 225.0
    z_w: Any = -0.68
    y_v: Any = -0.15
    k12: Any = 86.0
    k13: Any = 8.0
    coll_min: Any = -0.218
    coll_max: Any = 0.314
    roll_min: Any = -0.14
    roll_max: Any = 0.14
    # --- docs/model.md section 14 (three-dimensional plants) ---
    iyy_s: Any = 300.0
    izz_s: Any = 400.0
    k_theta: Any = 2.0
    k_q: Any = 8.0
    k_psi: Any = 1.0
    k_r: Any = 4.0
    n_max: Any = math.inf
    k14: Any = 64.0
    k15: Any = 6.0
    k16: Any = 40.0
    k17: Any = 4.0
    k_qz: Any = 0.02
    x_u: Any = -0.12
    pitch_min: Any = -0.14
    pitch_max: Any = 0.14
    yaw_min: Any = -0.2
    yaw_max: Any = 0.2

    # --- derived constants (docs/model.md section 3 and 5); work on tracers ---
    @property
    def alpha(self):
        """Moment arm of thruster 1 [m] (Eq. 5)."""
        return self.arm

    @property
    def beta(self):
        """Moment arm of thruster 2 [m] (Eq. 5)."""
        return -self.arm

    @property
    def z_theta(self):
        """Vertical acceleration per radian of collective at hover [m/s^2/rad]."""
        return self.k_nl * self.c_atm**3 / (3.0 * self.m_h)

    @property
    def theta_hover(self):
        """Collective pitch that holds hover, Eq. 7 solved for Gamma = m_h g_h [rad]."""
        return (self.m_h * self.g_h / self.k_nl + self.c_atm**2 / 2.0) * 3.0 / self.c_atm**3

    def replace(self, **overrides) -> "Params":
        """A copy with `overrides` applied and validated."""
        return _build(self, overrides)


FIELDS = tuple(f.name for f in dataclasses.fields(Params))

# Fields that must be strictly positive, and the text used in their error message.
_POSITIVE = ("g_s", "m_s", "ixx_s", "g_h", "m_h", "k_nl", "c_atm", "act_a0", "act_b0", "k12",
             "iyy_s", "izz_s", "k14", "k16", "n_max")
_NON_NEGATIVE = ("k_z", "k_w", "k_phi", "k_p", "act_a1", "k13",
                 "k_theta", "k_q", "k_psi", "k_r", "k15", "k17")
#: Fields that may be +-inf (the thrust and yaw-torque limits; params files write "inf").
MAY_BE_INFINITE = ("f_min", "f_max", "n_max")
_ORDERED = (("f_min", "f_max"), ("coll_min", "coll_max"), ("roll_min", "roll_max"),
            ("pitch_min", "pitch_max"), ("yaw_min", "yaw_max"))


def validate_params(p: Params, name: str = "params") -> Params:
    """Raise ValueError naming the field when a concrete `Params` is out of range.

    Tracers (inside jit / vmap / grad) are skipped: they cannot be checked eagerly.
    Batched leaves (for Monte-Carlo) are checked element-wise.
    """
    if not isinstance(p, Params):
        raise TypeError(f"{name} must be a jaxemu.Params, got {type(p).__name__}")
    for f in FIELDS:
        v = getattr(p, f)
        if isinstance(v, jax.core.Tracer):
            continue
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{name}.{f} must be a real number, got {v!r}") from None
        if np.any(np.isnan(a)) or (f not in MAY_BE_INFINITE and not np.all(np.isfinite(a))):
            allowed = "a real number (+-inf allowed)" if f in MAY_BE_INFINITE else "a finite number"
            raise ValueError(f"{name}.{f} must be {allowed}, got {v!r}")
        if f in _POSITIVE and np.any(a <= 0):
            raise ValueError(f"{name}.{f} must be > 0, got {v!r}")
        if f in _NON_NEGATIVE and np.any(a < 0):
            raise ValueError(f"{name}.{f} must be >= 0, got {v!r}")
        if f == "arm" and np.any(a == 0):
            raise ValueError(f"{name}.arm must be non-zero (thruster moment arm, m), got {v!r}")
    for lo, hi in _ORDERED:
        a, b = getattr(p, lo), getattr(p, hi)
        if is_concrete((a, b)) and np.any(np.asarray(a, float) >= np.asarray(b, float)):
            raise ValueError(f"{name}.{lo} must be < {name}.{hi}, got {a!r} >= {b!r}")
    return p


def _build(base: Params, overrides: dict) -> Params:
    unknown = sorted(set(overrides) - set(FIELDS))
    if unknown:
        raise ValueError(
            f"unknown Params field(s) {unknown}; allowed: {', '.join(FIELDS)}")
    return validate_params(dataclasses.replace(base, **overrides))


def paper_params(**overrides) -> Params:
    """The paper's constants (docs/model.md section 8, `paper` preset), with keyword overrides.

    `k_nl` is stored, not derived: overriding `c_atm` or `m_h` changes `z_theta` and
    `theta_hover` and leaves the rotor constant alone.
    """
    return _build(Params(), overrides)


def mars_params(**overrides) -> Params:
    """Mars preset: `g_s = 3.711`, thrust per thruster in [0, 3000] N (docs/model.md section 8),
    reaction-control yaw torque within +-200 N m (`n_max`, section 14).

    A cubic descent stays feasible only if 6 |z0| / tf^2 <= g_s (no downward thrust).
    """
    return _build(Params(g_s=3.711, f_min=0.0, f_max=3000.0, n_max=200.0), overrides)
