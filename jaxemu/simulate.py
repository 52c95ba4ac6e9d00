"""The closed loop "controller -> thrusters -> spacecraft -> emulator -> sticks -> helicopter" as
one pure step function under `lax.scan` (SPEC section 6), its `Rollout` and tracking errors.
"""
from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .emulator import (EmulatorInput, Gains, check_inversion, check_mode, check_reference,
                       emulator_init, emulator_step, reference_sticks,
                       spacecraft_reference_sticks)
from .helicopter import HelicopterState, Sticks, helicopter_init, helicopter_step
from .params import Params, is_concrete, validate_params
from .spacecraft import SpacecraftState, spacecraft_init, spacecraft_step, trajectory_controller
from .trajectory import HeightSample, RollSample, Trajectory

__all__ = ["Rollout", "TrackingErrors", "simulate", "tracking_errors", "n_steps_for",
           "check_simulate_options",
           "DIVERGE_POSITION", "DIVERGE_ROLL", "make_closed_loop_step", "LoopState",
           "StepInputs", "Disturbance", "HeldTrajectory", "is_diverged", "prepare_rollout",
           "Prepared"]

#: A rollout is flagged `diverged` when a state is non-finite, or when |z| or |y| of either
#: craft exceeds DIVERGE_POSITION [m], or |phi| exceeds DIVERGE_ROLL [rad] (thrust pointing
#: sideways or down: the emulation has failed).
DIVERGE_POSITION = 1.0e4
DIVERGE_ROLL = math.pi / 2


class Rollout(NamedTuple):
    """One closed-loop run. States at t_0..t_n (n + 1 samples), inputs at t_0..t_{n-1}."""
    t: Any                  # [s], t_k = k dt
    z_s: Any                # spacecraft z [m], positive down
    phi_s: Any              # spacecraft roll [rad]
    y_s: Any                # spacecraft lateral position [m]
    z_h: Any                # helicopter z [m]
    phi_h: Any
    y_h: Any
    z_d: Any                # desired z [m] (Eq. 1)
    phi_d: Any              # desired roll [rad] (Eq. 2)
    f1: Any                 # clipped thrusts [N] (n samples)
    f2: Any
    delta_coll: Any         # applied (clipped) sticks [rad]
    delta_roll: Any
    delta_collref: Any      # reference sticks from the inversion [rad]
    delta_rollref: Any
    delta_coll_newref: Any  # Eq. 15, 16
    delta_roll_newref: Any
    delta_coll_emu: Any     # Eq. 10 emulator commands (scaled as the mode says)
    delta_roll_emu: Any
    saturated: Any          # a stick was clipped at this step (n samples)
    stick_excess: Any       # |command - applied| of both sticks [rad] (n), for soft penalties
    valid: Any              # sample belongs to this trajectory's own [0, tf] (n + 1)
    diverged: Any           # non-finite or out-of-bound state among the valid samples
    spacecraft: SpacecraftState  # full states (n + 1 samples)
    helicopter: HelicopterState


class TrackingErrors(NamedTuple):
    """Emulation error helicopter - spacecraft and guidance error z_s - z_d (SPEC section 7),
    max-abs and RMS over the valid state samples t_0..t_n."""
    max_ez: Any
    rms_ez: Any
    max_ephi: Any
    rms_ephi: Any
    max_ey: Any
    rms_ey: Any
    max_guidance: Any
    rms_guidance: Any


class LoopState(NamedTuple):
    spacecraft: SpacecraftState
    helicopter: HelicopterState
    emulator: Any


class Disturbance(NamedTuple):
    """Per-step disturbances (Monte-Carlo): gusts on the helicopter [m/s] and sensor noise on
    the helicopter state the `feedback` law reads [m, rad]."""
    w_gust: Any
    v_gust: Any
    noise_h: Any
    noise_phi: Any


class StepInputs(NamedTuple):
    t: Any
    coll_ref: Any
    roll_ref: Any
    disturbance: Any = None    # a Disturbance, or None (SPEC's undisturbed model)


def n_steps_for(tf, dt: float) -> int:
    """n = round(tf / dt) for a concrete tf (the largest, for a batch)."""
    return int(np.round(np.max(np.asarray(tf, dtype=float)) / dt))


class HeldTrajectory(NamedTuple):
    """The desired trajectory, held at its end for padded steps past its own n steps (only in
    batches of different tf; never inside a trajectory's own [0, tf])."""
    traj: Trajectory
    t_hold: Any

    def height(self, t):
        s = self.traj.height(t)
        hf = -self.traj.zf + 0.0 * s.h
        hold = HeightSample(hf, 0.0 * s.h, 0.0 * s.h, 0.0 * s.h, 0.0 * s.h)
        return HeightSample(*(jnp.where(t > self.t_hold, b, a) for a, b in zip(s, hold)))

    def roll(self, t):
        s = self.traj.roll(t)
        hold = RollSample(self.traj.phif + 0.0 * s.phi, 0.0 * s.phi, 0.0 * s.phi)
        return RollSample(*(jnp.where(t > self.t_hold, b, a) for a, b in zip(s, hold)))


def make_closed_loop_step(gains: Gains, params: Params, model: Params, controller: Callable, *,
                          dt: float, mode: str, saturate: bool, reference: str = "desired",
                          inversion: str = "linear"):
    """The composed scan body `(LoopState, StepInputs) -> (LoopState, outputs)`.

    Order at step k (SPEC section 6): thrusts from the controller (clipped), emulator signals,
    PID and sticks, then RK4 of both plants over [t_k, t_k + dt] with inputs held. With
    `reference="spacecraft"` the xs reference sticks are ignored and recomputed from x_s.
    """
    def step(carry: LoopState, xs):
        x_s, x_h, emu = carry
        t, coll_ref, roll_ref, dist = xs
        if reference == "spacecraft":
            coll_ref, roll_ref = spacecraft_reference_sticks(x_s, t, params, controller, model,
                                                             inversion)
        x_s_next, sc = spacecraft_step(x_s, t, params, dt=dt, controller=controller)
        h_meas, phi_meas = x_h.h, x_h.phi
        if dist is not None:
            h_meas, phi_meas = h_meas + dist.noise_h, phi_meas + dist.noise_phi
        inp = EmulatorInput(coll_ref, roll_ref, sc.f1, sc.f2, sc.d2z, x_s.h, x_s.phi,
                            h_meas, phi_meas)
        emu_next, eo = emulator_step(emu, inp, gains, model, dt=dt, mode=mode,
                                     saturate=saturate, plant=params)
        u_h = (eo.coll, eo.roll) if dist is None else (eo.coll, eo.roll, dist.w_gust, dist.v_gust)
        x_h_next, _ = helicopter_step(x_h, u_h, params, dt=dt)
        return LoopState(x_s_next, x_h_next, emu_next), (x_s, x_h, sc, eo, coll_ref, roll_ref)

    return step


def is_diverged(x_s: SpacecraftState, x_h: HelicopterState):
    """Element-wise: a state is non-finite or out of bounds (DIVERGE_POSITION, DIVERGE_ROLL)."""
    finite = jnp.all(jnp.stack([jnp.isfinite(a) for a in (*x_s, *x_h)]), axis=0)
    pos = jnp.maximum(jnp.maximum(jnp.abs(x_s.h), jnp.abs(x_h.h)),
                      jnp.maximum(jnp.abs(x_s.y), jnp.abs(x_h.y)))
    roll = jnp.maximum(jnp.abs(x_s.phi), jnp.abs(x_h.phi))
    return ~finite | (pos > DIVERGE_POSITION) | (roll > DIVERGE_ROLL)


def _scan(step, carry, xs, n: int, block: int | None):
    """lax.scan, or with `block`: scan over rematerialised segments of `block` steps
    (`jax.checkpoint`), so a gradient stores one carry per segment and recomputes inside."""
    if block is None or block >= n:
        return jax.lax.scan(step, carry, xs)
    nb, rest = divmod(n, block)
    head = jax.tree_util.tree_map(lambda a: a[: nb * block].reshape((nb, block) + a.shape[1:]), xs)

    @jax.checkpoint
    def segment(c, x):
        return jax.lax.scan(step, c, x)

    carry, ys = jax.lax.scan(segment, carry, head)
    ys = jax.tree_util.tree_map(lambda a: a.reshape((nb * block,) + a.shape[2:]), ys)
    if rest:
        tail = jax.tree_util.tree_map(lambda a: a[nb * block:], xs)
        carry, ys_tail = jax.lax.scan(step, carry, tail)
        ys = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), ys, ys_tail)
    return carry, ys


def _append(traj_k, last):
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b[None]]), traj_k, last)


class Prepared(NamedTuple):
    """What a rollout of one trajectory starts from (shared by simulate and Monte-Carlo)."""
    t_all: Any        # t_0..t_n
    valid: Any        # (n + 1,) k <= round(tf / dt)
    desired: Any      # HeldTrajectory
    xs: StepInputs    # per-step inputs t_k and reference sticks (no disturbance)
    carry0: LoopState
    step: Callable


def prepare_rollout(traj, gains, params, model, controller, *, dt, n, mode, saturate,
                    inversion, reference, dh0=0.0, dphi0=0.0) -> Prepared:
    """Initial state (SPEC section 6; `dh0`, `dphi0` offset the helicopter for Monte-Carlo),
    the per-step inputs and the closed-loop step of one trajectory."""
    k = jnp.arange(n + 1)
    t_all = k.astype(jnp.result_type(float)) * dt
    n_own = jnp.round(traj.tf / dt)
    valid = k <= n_own
    desired = HeldTrajectory(traj, (n_own + 0.5) * dt)
    ctrl = trajectory_controller(desired) if controller is None else controller
    t = t_all[:-1]
    if reference == "desired":
        coll_ref, roll_ref = reference_sticks(desired, t, model, inversion)
    else:
        coll_ref = roll_ref = jnp.zeros_like(t)
    x_s0 = spacecraft_init(traj, params)
    x_h0 = helicopter_init(x_s0.h + dh0, x_s0.phi + dphi0, params)
    carry0 = LoopState(x_s0, x_h0, emulator_init(x_s0.h))
    step = make_closed_loop_step(gains, params, model, ctrl, dt=dt, mode=mode, saturate=saturate,
                                 reference=reference, inversion=inversion)
    return Prepared(t_all, valid, desired, StepInputs(t, coll_ref, roll_ref), carry0, step)


def _simulate_one(traj, gains, params, model, controller, *, dt, n, mode, saturate, inversion,
                  checkpoint, reference):
    t_all, valid, desired, xs, carry0, step = prepare_rollout(
        traj, gains, params, model, controller, dt=dt, n=n, mode=mode, saturate=saturate,
        inversion=inversion, reference=reference)
    last, (xs_k, xh_k, sc, eo, coll_ref, roll_ref) = _scan(step, carry0, xs, n, checkpoint)
    x_s = _append(xs_k, last.spacecraft)
    x_h = _append(xh_k, last.helicopter)

    diverged = jnp.any(is_diverged(x_s, x_h) & valid)

    return Rollout(
        t=t_all, z_s=-x_s.h, phi_s=x_s.phi, y_s=x_s.y, z_h=-x_h.h, phi_h=x_h.phi, y_h=x_h.y,
        z_d=-desired.height(t_all).h, phi_d=desired.roll(t_all).phi,
        f1=sc.f1, f2=sc.f2, delta_coll=eo.coll, delta_roll=eo.roll,
        delta_collref=coll_ref, delta_rollref=roll_ref,
        delta_coll_newref=eo.coll_newref, delta_roll_newref=eo.roll_newref,
        delta_coll_emu=eo.coll_emu, delta_roll_emu=eo.roll_emu, saturated=eo.saturated,
        stick_excess=eo.excess,
        valid=valid, diverged=diverged, spacecraft=x_s, helicopter=x_h)


_STATIC = ("controller", "dt", "n", "mode", "saturate", "inversion", "checkpoint", "reference")
_simulate_jit = jax.jit(_simulate_one, static_argnames=_STATIC)


def check_simulate_options(dt, n_steps, mode, saturate, inversion, controller, checkpoint,
                           reference):
    """Validate simulate's static options eagerly; ValueError/TypeError naming the option."""
    check_mode(mode)
    check_inversion(inversion)
    check_reference(reference)
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (
            math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive finite Python float (s), got {dt!r}")
    if not isinstance(saturate, bool):
        raise TypeError(f"saturate must be True or False, got {saturate!r}")
    if controller is not None and not callable(controller):
        raise TypeError(f"controller must be a function (t, x_s, params) -> (F1, F2), "
                        f"got {type(controller).__name__}")
    for name, v in (("n_steps", n_steps), ("checkpoint", checkpoint)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer))
                              or v < 1):
            raise ValueError(f"{name} must be a positive int or None, got {v!r}")


def simulate(traj: Trajectory, gains: Gains, params: Params, *, dt: float = 0.01,
             mode: str = "paper", saturate: bool = True, inversion: str = "linear",
             controller: Callable | None = None, model: Params | None = None,
             n_steps: int | None = None, checkpoint: int | None = None,
             reference: str = "desired") -> Rollout:
    """Fly the closed loop along `traj` (SPEC sections 2-7) and return the `Rollout`.

    Args:
      traj: desired trajectory (`landing_trajectory`); a batched one is run under `vmap` and
        gives a batched Rollout.
      gains: emulator `Gains` (`default_gains(mode)`).
      params: the plants' `Params`.
      dt: step [s]; the run has n = round(tf/dt) steps (SPEC section 6).
      mode: stick law, "paper" | "literal" | "feedback" (SPEC section 5).
      saturate: clip the sticks to their limits.
      inversion: reference-stick inversion, "linear" (the paper's) | "coupled".
      controller: a pure `(t, x_s, params) -> (F1, F2)` replacing Eq. 6 (a landing algorithm
        under test); its thrusts are clipped to [f_min, f_max] like Eq. 6's.
      model: the emulator's own constants (default: `params`).
      n_steps: number of steps; needed when `traj.tf` is traced (under jit / vmap). In a
        batch of different tf, samples past a trajectory's own round(tf/dt) steps are marked
        `valid = False` (its desired trajectory is held at its end there).
      checkpoint: if set, rematerialise the scan in segments of this many steps
        (`jax.checkpoint`): memory of a gradient grows with n/checkpoint, not n.
      reference: what the reference sticks invert: "desired" (SPEC section 5) or "spacecraft"
        (beyond SPEC, off by default: the spacecraft's simulated state, exact derivatives by
        `jax.jvp`; see `spacecraft_reference_sticks`).
    """
    return run_closed_loop(_simulate_jit, traj, gains, params, dt=dt, mode=mode,
                           saturate=saturate, inversion=inversion, controller=controller,
                           model=model, n_steps=n_steps, checkpoint=checkpoint,
                           reference=reference)


def run_closed_loop(jitted, traj, gains, params, *, dt, mode, saturate, inversion, controller,
                    model, n_steps, checkpoint, reference):
    """Validate `simulate`'s arguments eagerly, resolve n_steps, and call the jitted one-
    trajectory rollout `jitted` (vmapped over a batched `traj`). Shared by `simulate` and
    `streaming_errors`."""
    check_simulate_options(dt, n_steps, mode, saturate, inversion, controller, checkpoint,
                           reference)
    if not isinstance(traj, Trajectory):
        raise TypeError(f"traj must be a jaxemu.Trajectory, got {type(traj).__name__}")
    if not isinstance(gains, Gains):
        raise TypeError(f"gains must be a jaxemu.Gains, got {type(gains).__name__}")
    validate_params(params, "params")
    model = params if model is None else validate_params(model, "model")
    if n_steps is None:
        if not is_concrete(traj.tf):
            raise ValueError("n_steps must be given when traj.tf is traced (inside jit/vmap): "
                             "pass n_steps=round(tf/dt)")
        n_steps = n_steps_for(traj.tf, dt)
        if n_steps < 1:
            raise ValueError(f"traj.tf must be at least dt/2 = {dt / 2} s, got {traj.tf!r}")
    kw = dict(dt=float(dt), n=int(n_steps), mode=mode, saturate=saturate, inversion=inversion,
              checkpoint=checkpoint, reference=reference)
    shape = traj.shape
    if shape == ():
        return jitted(traj, gains, params, model, controller, **kw)
    flat = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, shape).reshape(-1), traj)
    out = jax.vmap(lambda tr: jitted(tr, gains, params, model, controller, **kw))(flat)
    return jax.tree_util.tree_map(lambda a: a.reshape(shape + a.shape[1:]), out)


def tracking_errors(rollout: Rollout) -> TrackingErrors:
    """Max-abs and RMS of e_z = z_h - z_s, e_phi, e_y and of the guidance error z_s - z_d over
    the valid state samples (SPEC section 7). Works on batched rollouts (last axis is time)."""
    m = rollout.valid
    cnt = jnp.sum(m, axis=-1)

    def stats(e):
        e = jnp.where(m, e, 0.0)
        return jnp.max(jnp.abs(e), axis=-1), jnp.sqrt(jnp.sum(e**2, axis=-1) / cnt)

    r = rollout
    return TrackingErrors(*stats(r.z_h - r.z_s), *stats(r.phi_h - r.phi_s),
                          *stats(r.y_h - r.y_s), *stats(r.z_s - r.z_d))
