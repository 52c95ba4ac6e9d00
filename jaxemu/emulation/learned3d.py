"""The 3-D emulation layer's side of the learned feed-forward (docs/model.md sections 14 and 15,
docs/learned.md): its feature vector, its four correction channels and their fixed scales.

The network is `jaxemu.LearnedFeedforward` (`learned.py`), built for this layer with
`LearnedFeedforward.spatial(model)` (feature tag "3d"); `layer3d.EmulationLayer3D` adds its
correction to the four reference sticks after the inversion and before the catch-up and the
law's D terms, as the planar layer does. As in the plane the features are signals of the
spacecraft side only (SPEC 15): the spacecraft's 12 states and its five clipped inputs, the
nominal model's four reference sticks, the three channels' Eq. 10 integrals, the desired
trajectory's height, roll and pitch (zeros without one: a divert) and time. Nothing of the
helicopter: the four feedback loops and their margins stay the PID's.

No equinox here (this module builds arrays only); `heave_scales`, the time, speed and length
units of both layers' scales, lives here so that `learned.py` imports this module and not the
reverse.
"""
from __future__ import annotations

import jax.numpy as jnp

__all__ = ["SPATIAL_FEATURES", "SPATIAL_CHANNELS", "SPATIAL_LEARNED", "spatial_scales",
           "spatial_features", "heave_scales"]

#: The 3-D feature vector, in order (`spatial_features`, scales `spatial_scales`).
SPATIAL_FEATURES = ("t", "x_s", "y_s", "z_s", "vx_s", "vy_s", "vz_s", "phi_s", "theta_s",
                    "psi_s", "p_s", "q_s", "r_s", "f1", "f2", "f3", "f4", "n",
                    "coll_ref", "roll_ref", "pitch_ref", "yaw_ref",
                    "i1_roll", "i2_roll", "i1_pitch", "i2_pitch", "i1_yaw", "i2_yaw",
                    "h_d", "dh_d", "phi_d", "dphi_d", "theta_d", "dtheta_d")
#: The 3-D correction's channels, in order.
SPATIAL_CHANNELS = ("coll", "roll", "pitch", "yaw")
#: What the 3-D layer supplies a network (`LearnedFeedforward.check`).
SPATIAL_LEARNED = dict(n_in=len(SPATIAL_FEATURES), n_out=len(SPATIAL_CHANNELS), features="3d")


def heave_scales(model) -> tuple:
    """(T [s], V [m/s], L [m]) of the emulator's model (concrete `Params`): T = 1/|z_w| the
    helicopter's heave time constant (1.47 s in the paper preset), V = g_h/|z_w| its terminal
    descent speed (14.4 m/s), L = V T (21.2 m); the units of both layers' feature scales."""
    zw, g = abs(float(model.z_w)), float(model.g_h)
    if not (zw > 0 and g > 0):
        raise ValueError(f"the learned feed-forward's scales need model.z_w != 0 and g_h > 0, "
                         f"got z_w = {model.z_w!r}, g_h = {model.g_h!r}")
    T, V = 1.0 / zw, g / zw
    return T, V, V * T


def spatial_scales(model) -> tuple:
    """(in_scale, out_scale) of the 3-D features and channels from the emulator's model
    (concrete `Params`), with the planar layer's T, V, L (`heave_scales`):

      t: T; x_s, y_s, z_s, h_d: L; vx_s, vy_s, vz_s, dh_d: V; phi_s, theta_s, psi_s, phi_d,
      theta_d: 1 rad; p_s, q_s, r_s, dphi_d, dtheta_d: 1/T [rad/s];
      f1 .. f4: m_s g_s / 4 [N] (hover thrust per thruster); n: izz_s / T^2 [N m] (the yaw
      torque of an angular acceleration of 1/T^2);
      coll_ref: theta_hover; roll_ref, pitch_ref, yaw_ref: roll_max, pitch_max, yaw_max [rad];
      i1_roll: ixx_s / (arm T) [N s], i2_roll: ixx_s / arm [N s^2]; the pitch pair the same
      with iyy_s; i1_yaw: izz_s / T [N m s], i2_yaw: izz_s [N m s^2] (each channel's sigma
      times i1 T or i2: an attitude change in rad, as in the plane);
      out: half of each stick's range [rad] (a network output of 1 moves a stick by half its
      range)."""
    T, V, L = heave_scales(model)
    m = lambda name: float(getattr(model, name))
    F, izz = m("m_s") * m("g_s") / 4.0, m("izz_s")
    rx, ry = m("ixx_s") / m("arm"), m("iyy_s") / m("arm")
    ins = (T, L, L, L, V, V, V, 1.0, 1.0, 1.0, 1.0 / T, 1.0 / T, 1.0 / T,
           F, F, F, F, izz / T**2,
           m("theta_hover"), m("roll_max"), m("pitch_max"), m("yaw_max"),
           rx / T, rx, ry / T, ry, izz / T, izz,
           L, V, 1.0, 1.0 / T, 1.0, 1.0 / T)
    half = lambda lo, hi: (m(hi) - m(lo)) / 2.0
    outs = (half("coll_min", "coll_max"), half("roll_min", "roll_max"),
            half("pitch_min", "pitch_max"), half("yaw_min", "yaw_max"))
    return ins, outs


def spatial_features(t, x_s, thrust, refs, roll, pitch, yaw, desired=None):
    """The 3-D feature vector `SPATIAL_FEATURES` (..., 34), unscaled: t [s], the spacecraft's
    `SpacecraftState3D`, its clipped (F1, F2, F3, F4, N), the nominal model's four reference
    sticks `refs`, the roll, pitch and yaw channels' `EmulatorState`s (i1, i2) and the desired
    trajectory's h_d, dh_d, phi_d, dphi_d, theta_d, dtheta_d (zeros without one)."""
    zero = 0.0 * x_s.z
    if desired is None:
        des = (zero,) * 6
    else:
        hs, rs, ps = desired.height(t), desired.roll(t), desired.pitch(t)
        des = tuple(v + zero for v in (hs.h, hs.dh, rs.phi, rs.dphi, ps.theta, ps.dtheta))
    cols = ((t + zero,) + tuple(x_s) + tuple(f + zero for f in thrust)
            + tuple(r + zero for r in refs)
            + (roll.i1, roll.i2, pitch.i1, pitch.i2, yaw.i1, yaw.i2) + des)
    return jnp.stack(jnp.broadcast_arrays(*cols), axis=-1)
