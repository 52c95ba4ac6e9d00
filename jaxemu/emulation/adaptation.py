"""Adaptive emulation (beyond the paper): the emulator learns, while it flies, what its model
gets wrong (option `adapt` of the stick law).

  * "none": the model as given (docs/model.md section 5).
  * "disturbance": disturbance observers of the lumped heave and roll accelerations. Heave:
        h' = v,  v' = (Gamma(theta_m) cos(phi) / m_h - g_h + z_w v) + d_h,  d_h' = 0
    with theta_m the model actuator driven by the applied collective stick; roll:
        phi' = p,  p' = -k13 p + k12 delta_roll + d_phi,  d_phi' = 0,
    each a continuous-time Luenberger observer corrected by the measured h (phi) with gains
    3 w, 3 w^2, w^3 (a triple error pole at -omega_h, -omega_phi), integrated with the model by
    RK4 over each step (the measurement interpolated linearly over it); w is capped at 2 / dt,
    inside RK4's stability region. The estimate corrects the reference sticks through the
    inverted model: delta_coll += -d_h a0 / (b0 z_theta cos(phi)), delta_roll += -d_phi / k12.
    The correction is exact in the `feedback` law, whose stick is the reference plus the PID;
    in `paper` / `literal` it enters through the PID error, scaled by the PID's gains.
  * "parameters": regularised, exponentially weighted least squares on the heave equation
    filtered by F(s) = w_f^2 / (s + w_f)^2:
        F[s^2 h] + g = r1 A0 F[theta_m cos(phi)] - r2 B0 F[cos(phi)] + r3 z_w0 F[s h],
    A0 = k_nl c^3 / (3 m_h), B0 = k_nl c^2 / (2 m_h) of the nominal model; the multipliers
    r = (r1, r2, r3) estimate the thrust effectiveness times the actuator gain, the thrust
    constant (k_nl/m_h with c_atm) and the heave damping. With psi the regressor and y the
    left side, in information form (lambda = exp(-dt / tau_forget)):
        R = lambda R + psi psi^T,   b = lambda b + psi y,
        r = (R + Q)^-1 (b + Q 1),   Q = (sigma_e^2 / p0) I,
    the least-squares fit of the last ~tau_forget seconds with a Gaussian prior r ~ N(1, p0)
    against an equation error of std sigma_e: a direction the data do not excite stays at its
    prior instead of winding up (plain RLS with forgetting divides its covariance by lambda
    every step in such directions). The estimates feed the inversion at every step:
    k_nl <- r2 k_nl, act_b0 <- (r1 / r2) act_b0, z_w <- r3 z_w.

Safety. Projection: the estimates are clipped to their bounds (d_h to +-d_max m/s^2, d_phi to
+-dphi_max rad/s^2, r to [1 - r_span, 1 + r_span], r_span < 1). Freezing (parameters): while the
regressor does not vary, nothing is learnt (R, b and r held). The rule: with m and v the
exponentially weighted mean and variance (time constant tau_forget) of psi, the excitation
v must be at least r_min |m|^2; in a still hover psi is constant and v = 0. A runaway estimate, one held at its bound, shows in
the rollout's status (`Status.ESTIMATE_BOUND`).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core import linsolve
from ..plants.helicopter import rotor_thrust, trim_stick
from ..core.integrate import rk4_step
from ..core.params import Params
from ..core.options import ADAPTS, DEFAULT_ADAPT, AdaptGains, as_adapt_gains

__all__ = ["ADAPTS", "AdaptGains", "DEFAULT_ADAPT", "AdaptState", "adapt_init", "adapt_step",
           "adapt_record", "adapted_model", "as_adapt_gains", "TUNABLE", "regressor",
           "converged_at_rest", "trim_offset"]

#: The adaptation numbers the tuner fits, per mode.
TUNABLE = {"disturbance": ("omega_h", "omega_phi"),
           "parameters": ("omega_f", "tau_forget", "p0")}   # sigma_e: only p0 / sigma_e^2 counts


class AdaptState(NamedTuple):
    theta: Any       # (2,) the model actuator's theta0 and its rate, driven by the applied stick
    obs_h: Any       # (3,) heave observer (h, v, d_h)
    obs_phi: Any     # (3,) roll observer (phi, p, d_phi)
    filt: Any        # (6,) filter states of h, theta_m cos(phi), cos(phi)
    r: Any           # (3,) relative parameter estimates
    b: Any           # (3,) weighted sum of psi y
    R: Any           # (3, 3) information matrix, weighted sum of psi psi^T
    ex: Any          # (4,) weighted mean and variance of psi (freezing rule)
    last: Any        # (4,) the previous step's applied sticks and measured h, phi
    started: Any     # False before step 0 (nothing to propagate yet)
    at_bound: Any    # an estimate is held at its bound (this step)


def trim_offset(trim, model: Params):
    """The measured trim stick `trim` [rad] minus the model's own (`trim_stick(model)`):
    the correction of the reference collective with trim="measured" and adapt="none"."""
    return trim - trim_stick(model)


def adapt_init(x_h0, model: Params, g: AdaptGains, adapt: str = "parameters",
               trim=None, dt: float = 0.01) -> AdaptState:
    """The estimator's state at t_0. `trim` None: the model contract's start (the model
    actuator at the model's trim, estimates at their prior). `trim` = the measured stick
    [rad] that held the helicopter's level hover before the start (option trim="measured",
    docs/model.md section 16.3): the state the estimator reaches over that hover. The model
    actuator sits at rest under that stick; "disturbance": the heave observer holds the
    acceleration the model predicts for it, with the opposite sign (its correction is then
    the trim offset); "parameters": the hover's equation, F[s^2 h] + g = g = psi0 . r with
    psi0 = (A0 theta_m, -B0, 0), enters the information as one forgetting window of
    samples, R = psi0 psi0^T / (1 - lambda), b = psi0 g / (1 - lambda), and r starts at
    (R + Q)^-1 (b + Q 1) (clipped to its bounds), as the update rule would give."""
    ft = jnp.result_type(float)
    z = jnp.zeros((), ft)
    c = jnp.cos(x_h0.phi)
    # the emulator cannot measure theta0: its model actuator starts at rest under the stick it
    # believes held the hover (the model's trim, or the measured one)
    coll = trim_stick(model) + z if trim is None else trim + z
    theta_m = model.theta_hover + z if trim is None else model.act_b0 * coll / model.act_a0
    r, b, R = jnp.ones(3, ft), jnp.zeros(3, ft), jnp.zeros((3, 3), ft)
    obs_h = jnp.stack([x_h0.h + z, z, z])
    if trim is not None and adapt == "disturbance":
        d_h = -(rotor_thrust(theta_m, model) / model.m_h - model.g_h)
        obs_h = obs_h.at[2].set(jnp.clip(d_h, -g.d_max, g.d_max))
    if trim is not None and adapt == "parameters":
        A0, B0 = _heave_coefficients(model)
        psi0 = jnp.stack([A0 * theta_m, -B0 + z, z])
        w = 1.0 / (1.0 - jnp.exp(-dt / g.tau_forget))
        R = w * jnp.outer(psi0, psi0)
        b = w * psi0 * model.g_h
        r = jnp.clip(_posterior(R, b, g), 1.0 - g.r_span, 1.0 + g.r_span)
    return AdaptState(
        theta=jnp.stack([theta_m, z]),
        obs_h=obs_h, obs_phi=jnp.stack([x_h0.phi + z, z, z]),
        filt=jnp.stack([x_h0.h + z, z, theta_m * c, z, c + z, z]),
        r=r, b=b, R=R, ex=jnp.zeros(4, ft),
        last=jnp.stack([coll, z, x_h0.h + z, x_h0.phi + z]),
        started=jnp.zeros((), bool), at_bound=jnp.zeros((), bool))


def adapted_model(model: Params, r) -> Params:
    """The inversion's model with the parameter estimates r (module docstring)."""
    return dataclasses.replace(model, k_nl=model.k_nl * r[1],
                               act_b0=model.act_b0 * r[0] / r[1], z_w=model.z_w * r[2])


def _filter2(x, u, w):
    """F(s) = w^2/(s + w)^2 as x1' = x2, x2' = w^2 (u - x1) - 2 w x2: (x1, x2) = (F[u],
    F[s u]); F[s^2 u] = x2'."""
    return jnp.stack([x[1], w**2 * (u - x[0]) - 2 * w * x[1]])


def _propagate(state: AdaptState, adapt: str, g: AdaptGains, model: Params, h, phi, dt):
    """Over the last interval [t_k-1, t_k]: the model actuator and what `adapt` uses of the
    observers (prediction and correction together, in continuous time; "disturbance") and the
    filters ("parameters"), with the sticks applied at t_k-1 held and the measured h, phi
    interpolated linearly between t_k-1 and t_k (so that every filtered signal sees the same
    interval). The states the mode does not use stay where they are."""
    coll, roll, h0, phi0 = state.last
    wf = g.omega_f
    w = jnp.minimum(g.omega_h, 2.0 / dt)
    wp = jnp.minimum(g.omega_phi, 2.0 / dt)
    Lh = jnp.stack([3 * w, 3 * w**2, w**3])
    Lp = jnp.stack([3 * wp, 3 * wp**2, wp**3])

    def f(x, u, _):
        s, theta, obs_h, obs_phi, filt = x
        hh, pp = h0 + (h - h0) * s, phi0 + (phi - phi0) * s
        dth = jnp.stack([theta[1], -model.act_a1 * theta[1] - model.act_a0 * theta[0]
                         + model.act_b0 * coll])
        c = jnp.cos(pp)
        dobs_h, dobs_p, dfilt = 0.0 * obs_h, 0.0 * obs_phi, 0.0 * filt
        if adapt == "disturbance":
            gamma = rotor_thrust(theta[0], model)
            dobs_h = jnp.stack([obs_h[1], gamma * c / model.m_h - model.g_h
                                + model.z_w * obs_h[1] + obs_h[2], 0.0 * obs_h[2]]) \
                + Lh * (hh - obs_h[0])
            dobs_p = jnp.stack([obs_phi[1], -model.k13 * obs_phi[1] + model.k12 * roll
                                + obs_phi[2], 0.0 * obs_phi[2]]) + Lp * (pp - obs_phi[0])
        else:
            dfilt = jnp.concatenate([_filter2(filt[0:2], hh, wf),
                                     _filter2(filt[2:4], theta[0] * c, wf),
                                     _filter2(filt[4:6], c, wf)])
        return (1.0 / dt + 0.0 * s, dth, dobs_h, dobs_p, dfilt)

    step = jnp.where(state.started, dt, 0.0)
    x = (jnp.zeros_like(h), state.theta, state.obs_h, state.obs_phi, state.filt)
    _, theta, obs_h, obs_phi, filt = rk4_step(f, x, None, None, step)
    return state._replace(theta=theta, obs_h=obs_h, obs_phi=obs_phi, filt=filt)


def _heave_coefficients(model: Params):
    """(A0, B0) = (k_nl c^3 / (3 m_h), k_nl c^2 / (2 m_h)) of the regression (module docstring)."""
    return (model.k_nl * model.c_atm**3 / (3 * model.m_h),
            model.k_nl * model.c_atm**2 / (2 * model.m_h))


def _posterior(R, b, g: AdaptGains):
    """r = (R + Q)^-1 (b + Q 1), Q = (sigma_e^2 / p0) I: the estimate the information (R, b)
    and the prior give (module docstring; no LAPACK)."""
    Q = (g.sigma_e**2 / g.p0) * jnp.eye(3, dtype=b.dtype)
    return linsolve.solve(R + Q, b + Q @ jnp.ones(3, b.dtype))


def regressor(state: AdaptState, model: Params):
    """psi = (A0 F[theta_m cos phi], -B0 F[cos phi], z_w F[s h]) of the nominal model (module
    docstring)."""
    A0, B0 = _heave_coefficients(model)
    f = state.filt
    return jnp.stack([A0 * f[2], -B0 * f[4], model.z_w * f[1]])


def converged_at_rest(state: AdaptState, model: Params) -> AdaptState:
    """The state after a long still hover: started, the excitation statistics at a constant
    regressor (mean psi, variance 0: the freezing rule closed), estimates as they are."""
    psi = regressor(state, model)
    return state._replace(ex=jnp.concatenate([psi, jnp.zeros(1, psi.dtype)]),
                          started=jnp.ones((), bool))


def adapt_step(state: AdaptState, adapt: str, g: AdaptGains, model: Params, h_meas, phi_meas,
               dt: float):
    """At t_k: propagate over the last interval, then correct with the measurements at t_k.
    Returns (state, stick corrections (coll, roll), the model the inversion uses at t_k).
    `adapt_record` stores the sticks applied at t_k for the next step."""
    zero = 0.0 * h_meas
    if adapt == "none":
        return state, (zero, zero), model
    state = _propagate(state, adapt, g, model, h_meas, phi_meas, dt)
    if adapt == "disturbance":
        obs_h, obs_phi = state.obs_h, state.obs_phi
        dh = jnp.clip(obs_h[2], -g.d_max, g.d_max)
        dphi = jnp.clip(obs_phi[2], -g.dphi_max, g.dphi_max)
        bound = (jnp.abs(obs_h[2]) >= g.d_max) | (jnp.abs(obs_phi[2]) >= g.dphi_max)
        obs_h, obs_phi = obs_h.at[2].set(dh), obs_phi.at[2].set(dphi)
        c = jnp.cos(phi_meas)
        d_coll = -dh * model.act_a0 / (model.act_b0 * model.z_theta * c)
        d_roll = -dphi / model.k12
        return (state._replace(obs_h=obs_h, obs_phi=obs_phi, at_bound=bound), (d_coll, d_roll),
                model)
    wf = g.omega_f
    f = state.filt
    y = wf**2 * (h_meas - f[0]) - 2 * wf * f[1] + model.g_h        # F[s^2 h] + g
    psi = regressor(state, model)
    lam = jnp.exp(-dt / g.tau_forget)
    # freezing rule: the regressor's variance over the window against its mean's size
    # (exponentially weighted mean and variance, updated in centred form: no cancellation)
    m_old, v_old = state.ex[:3], state.ex[3]
    dev = psi - m_old
    m = jnp.where(state.started, m_old + (1 - lam) * dev, psi)
    v = jnp.where(state.started, lam * (v_old + (1 - lam) * (dev @ dev)), 0.0 * v_old)
    ex = jnp.concatenate([m, v[None]])
    rich = (v >= g.r_min * (m @ m)) & state.started
    R_new = lam * state.R + jnp.outer(psi, psi)
    b_new = lam * state.b + psi * y
    r_new = _posterior(R_new, b_new, g)
    r = jnp.where(rich, r_new, state.r)
    R = jnp.where(rich, R_new, state.R)
    b = jnp.where(rich, b_new, state.b)
    lo, hi = 1.0 - g.r_span, 1.0 + g.r_span
    bound = jnp.any((r <= lo) | (r >= hi))
    r = jnp.clip(r, lo, hi)
    return (state._replace(r=r, b=b, R=R, ex=ex, at_bound=bound), (zero, zero),
            adapted_model(model, r))


def adapt_record(state: AdaptState, h_meas, phi_meas, coll, roll) -> AdaptState:
    """Store the sticks applied at t_k and the measurements at t_k for the next step."""
    return state._replace(last=jnp.stack([coll, roll, h_meas, phi_meas]),
                          started=jnp.ones_like(state.started))
