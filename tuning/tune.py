"""Gradient tuning of the emulator gains over batches of landing trajectories.

    python -m tuning.tune [--mode paper|literal|feedback] [--protocol joint|paper] [--steps N]
                          [--seed S] [--out FILE] [--resume] [--float64] ...

Adam (optax) on `jax.value_and_grad` of the loss through the whole closed loop; a guard rejects
steps whose loss or gradient is non-finite or whose rollout diverged, and cuts the learning
rate. FILE (default gains.json) is written atomically every K steps and at the end; --resume
continues from it and ends bit-for-bit where an uninterrupted run ends.
"""
from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import signal
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je

from .batches import Ranges, default_ranges, grid_batch, heldout_batch, random_batch
from .gainsfile import (GainsFileError, decode_tree, encode_tree, options_diff, read_gains_file,
                        versions, write_json_atomic)
from .loss import LossConfig, batch_loss, check_options
from .optim import (ALL_MASK, D_MASK, PID_MASK, GuardState, curvature_scales, from_theta,
                    guarded_step, hessian_diagonal, make_optimizer, step_size, to_theta)

__all__ = ["TuneConfig", "tune", "training_batch", "main", "PROTOCOLS"]

PROTOCOLS = ("joint", "paper")


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Everything that determines a tuning run (stored in the gains file as "config").

    mode: stick law; protocol: "joint" (all eight gains on the batch) or "paper" (the six PID
    gains on trial 1 alone for the first half of the steps, then D and D1 on the batch);
    steps: optimiser steps; lr: Adam learning rate on the scaled gains; clip: global-norm
    gradient clip; batch: training trajectories; grid: a grid batch instead of random draws;
    ranges: z0/phi0/tf ranges (default per mode); loss: LossConfig; options: simulate keywords
    (only those that differ from their defaults are recorded); seed: PRNG seed of the batch;
    checkpoint_every: steps between checkpoints. robust: None, or "mean" / "cvar": draw a
    fresh batch each step (key fold_in(seed, step)) with the plant constants perturbed as in
    `jaxemu.montecarlo.ScenarioDist` (nominal emulator model) and minimise the mean or the
    CVaR at level `alpha` of the per-trajectory losses.
    """
    mode: str = "paper"
    protocol: str = "joint"
    steps: int = 300
    lr: float = 0.1
    clip: float = 1.0
    batch: int = 64
    grid: bool = False
    ranges: Ranges | None = None
    loss: LossConfig = LossConfig()
    options: dict = dataclasses.field(default_factory=dict)
    seed: int = 0
    checkpoint_every: int = 25
    robust: str | None = None
    alpha: float = 0.9

    def __post_init__(self):
        if self.robust not in (None, "mean", "cvar"):
            raise ValueError(f"robust must be 'mean' or 'cvar', got {self.robust!r}")
        if not (isinstance(self.alpha, (int, float)) and 0 <= self.alpha < 1):
            raise ValueError(f"alpha must be in [0, 1), got {self.alpha!r}")
        if self.robust == "cvar" and self.loss.cvar_alpha != self.alpha:
            object.__setattr__(self, "loss", dataclasses.replace(self.loss, cvar_alpha=self.alpha))
        je.emulator.check_mode(self.mode)
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        for name in ("steps", "batch", "checkpoint_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if self.protocol == "paper" and self.steps < 2:
            raise ValueError("protocol 'paper' needs steps >= 2 (two stages)")
        if self.protocol == "paper" and self.robust:
            raise ValueError("--robust works with protocol 'joint' only")
        for name in ("lr", "clip"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if self.ranges is None:
            object.__setattr__(self, "ranges", default_ranges(self.mode))
        object.__setattr__(self, "options", options_diff(check_options(dict(self.options))))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["ranges"] = self.ranges.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TuneConfig":
        d = dict(d)
        d["ranges"] = Ranges.from_dict(d["ranges"])
        d["loss"] = LossConfig(**d["loss"])
        return cls(**d)


def training_batch(cfg: TuneConfig) -> je.Trajectory:
    if cfg.grid:
        k = max(2, round(cfg.batch ** (1 / 3)))
        return grid_batch(cfg.ranges, (k, k, k))
    return random_batch(jax.random.PRNGKey(cfg.seed), cfg.batch, cfg.ranges)


def _stages(cfg: TuneConfig, train):
    """[(first step, last step + 1, mask, batch)] of the protocol."""
    if cfg.protocol == "joint":
        return [(0, cfg.steps, ALL_MASK, train)]
    trial1 = je.landing_trajectory(np.array([je.TRIAL_1[0]]), np.array([je.TRIAL_1[1]]),
                                   np.array([je.TRIAL_1[2]]))
    half = cfg.steps // 2
    return [(0, half, PID_MASK, trial1), (half, cfg.steps, D_MASK, train)]


_STATIC = ("mode", "n_steps", "options", "loss", "batched")


def _loss(gains, batch, params, *, mode, n_steps, options, loss, batched=False):
    """`params` is a (plant, model) pair when `batched` (one plant per trajectory)."""
    plant, model = params if batched else (params, None)
    value, aux = batch_loss(gains, batch, plant, loss, mode=mode, n_steps=n_steps,
                            options=dict(options), model=model, params_batched=batched)
    return value, jnp.any(aux.diverged)


@functools.partial(jax.jit, static_argnames=_STATIC)
def _value_and_grad(theta, scales, batch, params, **static):
    f = lambda th: _loss(from_theta(th, scales), batch, params, **static)
    return jax.value_and_grad(f, has_aux=True)(theta)


@functools.partial(jax.jit, static_argnames=_STATIC)
def _hessian_diagonal(v0, batch, params, **static):
    f = lambda v: _loss(je.Gains(*(v[i] for i in range(8))), batch, params, **static)[0]
    return hessian_diagonal(f, v0)


def _static(cfg: TuneConfig, batch, batched: bool = False) -> dict:
    """The compile-time part of the loss: module-level jits are reused across runs."""
    tf_max = cfg.ranges.tf[1] if batched else batch.tf
    return dict(mode=cfg.mode, n_steps=je.n_steps_for(tf_max, cfg.options.get("dt", 0.01)),
                options=tuple(sorted(cfg.options.items())), loss=cfg.loss, batched=batched)


def _objective(cfg: TuneConfig, batch, scales, params):
    """theta -> ((loss, any diverged), grad), jitted."""
    sc = jnp.asarray(scales, dtype=jnp.result_type(float))
    st = _static(cfg, batch)
    return lambda theta: _value_and_grad(theta, sc, batch, params, **st)


def robust_batch(cfg: TuneConfig, step: int, params):
    """The fresh uncertain batch of `step`: trajectories from cfg.ranges and perturbed plant
    constants (jaxemu.montecarlo.ScenarioDist's default spreads), from fold_in(seed, step)."""
    from jaxemu.montecarlo import ScenarioDist, perturbed_params, sample_scenarios
    r = cfg.ranges
    dist = ScenarioDist(z0=r.z0, phi0=r.phi0, tf=r.tf, amax=r.amax)
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), step)
    sc = sample_scenarios(key, jnp.arange(cfg.batch), dist)
    traj = je.landing_trajectory(sc.z0, sc.phi0, sc.tf)
    plants = jax.vmap(lambda s: perturbed_params(params, s))(sc.scale)
    return traj, (plants, params)


def _robust_objective(cfg: TuneConfig, scales, params):
    """(theta, step) -> ((loss, any diverged), grad) on the fresh batch of that step."""
    sc = jnp.asarray(scales, dtype=jnp.result_type(float))
    traj0, _ = robust_batch(cfg, 0, params)
    st = _static(cfg, traj0, batched=True)

    def vg(theta, step):
        traj, pm = robust_batch(cfg, step, params)
        return _value_and_grad(theta, sc, traj, pm, **st)
    return vg


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.t0, self.k0 = total, enabled, time.time(), None
        self.tty = sys.stderr.isatty()

    def __call__(self, k: int, loss: float, best: float, rejected: int):
        if not self.enabled:
            return
        if self.k0 is None:
            self.k0, self.t0 = k, time.time()
            return
        rate = (k - self.k0) / max(time.time() - self.t0, 1e-9)
        eta = (self.total - k) / rate if rate > 0 else float("inf")
        w = 24
        fill = int(w * k / self.total)
        line = (f"[{'#' * fill}{'.' * (w - fill)}] step {k}/{self.total}  loss {loss:.4g}  "
                f"best {best:.4g}  rejected {rejected}  {rate:.1f} steps/s  ETA {eta:.0f}s")
        if self.tty:
            print("\r" + line, end="\n" if k == self.total else "", file=sys.stderr, flush=True)
        elif k == self.total or k % max(1, self.total // 10) == 0:
            print(line, file=sys.stderr, flush=True)


class _Stop:
    """SIGTERM turns into KeyboardInterrupt, so both leave a valid checkpoint."""
    def __enter__(self):
        self.old = signal.getsignal(signal.SIGTERM)
        def handler(signum, frame):
            raise KeyboardInterrupt("SIGTERM")
        try:
            signal.signal(signal.SIGTERM, handler)
        except ValueError:      # not the main thread
            self.old = None
        return self

    def __exit__(self, *exc):
        if self.old is not None:
            signal.signal(signal.SIGTERM, self.old)
        return False


def _payload(cfg, scales, state: GuardState, *, step, stage, rejected, history, best_loss,
             best_theta, stage1_theta, done):
    gains = from_theta(best_theta, scales)
    ckpt = {"step": step, "stage": stage, "done": done, "theta": encode_tree(state.theta),
            "opt_state": encode_tree(state.opt_state), "loss": float(state.loss),
            "grad": encode_tree(state.grad), "best_loss": best_loss,
            "best_theta": encode_tree(best_theta), "scales": [float(s) for s in scales],
            "stage1_theta": None if stage1_theta is None else encode_tree(stage1_theta)}
    return {"gains": {k: float(v) for k, v in zip(je.Gains._fields, gains)}, "mode": cfg.mode,
            "options": cfg.options, "protocol": cfg.protocol, "loss_history": history,
            "config": cfg.to_dict(), "seed": cfg.seed, "versions": versions(),
            "rejected_steps": rejected, "x64": bool(jax.config.jax_enable_x64),
            "checkpoint": ckpt}


def tune(cfg: TuneConfig, out: str, *, resume: bool = False, progress: bool = True,
         stop_after: int | None = None, wrap_value_and_grad=None, params=None) -> dict:
    """Run (or resume) the tuning described by `cfg`, writing the gains file `out`.

    stop_after: stop after this many steps of this call (leaving a checkpoint), as an
    interruption would. wrap_value_and_grad: a function wrapping the jitted value-and-grad (for
    tests that plant a failure). Returns the final payload. Ctrl-C or SIGTERM during the
    steps writes a checkpoint and raises KeyboardInterrupt; before the first step nothing is
    written.
    """
    with _Stop():
        return _tune(cfg, out, resume=resume, progress=progress, stop_after=stop_after,
                     wrap_value_and_grad=wrap_value_and_grad, params=params)


def _tune(cfg, out, *, resume, progress, stop_after, wrap_value_and_grad, params):
    params = je.paper_params() if params is None else params
    start = je.default_gains(cfg.mode)
    opt = make_optimizer(cfg.lr, cfg.steps, cfg.clip)
    train = training_batch(cfg)
    stages = _stages(cfg, train)
    prev = read_gains_file(out) if resume else None
    if prev is not None:
        scales = np.asarray(prev["checkpoint"]["scales"], float)
    else:
        st = _static(cfg, train)
        scales = curvature_scales(None, start, cfg.mode,
                                  diag_fn=lambda v: _hessian_diagonal(v, train, params, **st))
    if cfg.robust:
        rvg = _robust_objective(cfg, scales, params)
        current = {"step": 0}
        vgs = [lambda th: rvg(th, current["step"])]
    else:
        vgs = [_objective(cfg, b, scales, params) for *_, b in stages]
    if wrap_value_and_grad is not None:
        vgs = [wrap_value_and_grad(v) for v in vgs]

    def enter_stage(s, theta):
        (loss, div), grad = vgs[s](theta)
        if not (bool(jnp.isfinite(loss)) and bool(jnp.all(jnp.isfinite(grad)))) or bool(div):
            raise ValueError(f"the starting gains of stage {s} give a non-finite loss or a "
                             f"diverged rollout (mode {cfg.mode!r})")
        return GuardState(theta, opt.init(theta), loss, grad * stages[s][2])

    theta0 = to_theta(start, scales)
    if prev is not None:
        if TuneConfig.from_dict(prev["config"]) != cfg:
            raise ValueError(f"--resume: {out} was written by a different configuration")
        c = prev["checkpoint"]
        template = GuardState(theta0, opt.init(theta0), jnp.asarray(0.0, theta0.dtype), theta0)
        state = GuardState(decode_tree(c["theta"], theta0), decode_tree(c["opt_state"],
                           template.opt_state), jnp.asarray(c["loss"], theta0.dtype),
                           decode_tree(c["grad"], theta0))
        step, stage, rejected = c["step"], c["stage"], prev["rejected_steps"]
        history, best_loss = list(prev["loss_history"]), c["best_loss"]
        best_theta = decode_tree(c["best_theta"], theta0)
        stage1 = None if c["stage1_theta"] is None else decode_tree(c["stage1_theta"], theta0)
    else:
        state, step, stage, rejected, history = enter_stage(0, theta0), 0, 0, 0, []
        best_loss, best_theta, stage1 = float(state.loss), theta0, None

    def snapshot(done):
        return _payload(cfg, scales, state, step=step, stage=stage, rejected=rejected,
                        history=history, best_loss=best_loss, best_theta=best_theta,
                        stage1_theta=stage1, done=done)

    bar = _Progress(cfg.steps, progress)
    bar(step, float(state.loss), best_loss, rejected)
    todo = cfg.steps if stop_after is None else min(cfg.steps, step + stop_after)
    try:
        while step < todo:
            if step >= stages[stage][1]:        # next stage of protocol "paper"
                stage1 = state.theta
                stage += 1
                state = enter_stage(stage, state.theta)
                best_loss, best_theta = float(state.loss), state.theta
            if cfg.robust:
                current["step"] = step + 1     # the batch the proposal is judged on
            state, accepted = guarded_step(opt, state, vgs[stage], stages[stage][2])
            rejected += not accepted
            step += 1
            history.append(float(state.loss))
            if float(state.loss) < best_loss:
                best_loss, best_theta = float(state.loss), state.theta
            bar(step, float(state.loss), best_loss, rejected)
            if step % cfg.checkpoint_every == 0 and step < cfg.steps:
                write_json_atomic(out, snapshot(False))
    except KeyboardInterrupt:
        write_json_atomic(out, snapshot(False))
        print(f"\ninterrupted at step {step}: checkpoint written to {out} (resume with "
              f"--resume)", file=sys.stderr)
        raise
    payload = snapshot(step >= cfg.steps)
    write_json_atomic(out, payload)
    if progress:
        print(f"{step}/{cfg.steps} steps, {rejected} rejected by the guard, final learning rate "
              f"{step_size(state.opt_state):.3g}", file=sys.stderr)
    return payload


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m tuning.tune", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Fit the emulator's PID and D/D1 gains by gradient descent (Adam) through "
                    "the closed loop, over a batch of landing trajectories.")
    ap.add_argument("--mode", choices=je.MODES, default="paper", help="stick law")
    ap.add_argument("--protocol", choices=PROTOCOLS, default="joint",
                    help="joint: all 8 gains on the batch; paper: PID on trial 1, then D, D1")
    ap.add_argument("--steps", type=int, default=300, help="optimiser steps")
    ap.add_argument("--seed", type=int, default=0, help="PRNG seed of the training batch")
    ap.add_argument("--out", default="gains.json", help="gains file (also the checkpoint)")
    ap.add_argument("--resume", action="store_true",
                    help="continue from --out's checkpoint with its stored configuration")
    ap.add_argument("--float64", action="store_true", help="run in double precision")
    ap.add_argument("--batch", type=int, default=64, help="training trajectories")
    ap.add_argument("--grid", action="store_true", help="grid training batch (~batch points)")
    ap.add_argument("--lr", type=float, default=0.1, help="Adam learning rate (scaled gains)")
    ap.add_argument("--clip", type=float, default=1.0, help="gradient global-norm clip")
    ap.add_argument("--z0", type=float, nargs=2, metavar=("LO", "HI"),
                    help="initial z range [m] (negative: above ground); default per mode")
    ap.add_argument("--phi0", type=float, nargs=2, metavar=("LO", "HI"), help="initial roll [rad]")
    ap.add_argument("--tf", type=float, nargs=2, metavar=("LO", "HI"), help="duration range [s]")
    ap.add_argument("--amax", type=float, default=12.0,
                    help="feasibility: keep 6|z0|/tf^2 <= amax [m/s^2]")
    ap.add_argument("--inversion", choices=je.INVERSIONS, default="coupled",
                    help="reference-stick inversion (simulate option; 'linear' is the paper's "
                         "and simulate's default, but leaves the roll/heave coupling that no "
                         "gain of the paper/literal laws can see)")
    ap.add_argument("--reference", choices=je.REFERENCES, default="desired",
                    help="invert the desired trajectory (SPEC) or the spacecraft's motion")
    ap.add_argument("--no-saturate", action="store_true", help="no stick limits")
    ap.add_argument("--z-scale", type=float, default=1.0, help="loss: e_z scale [m]")
    ap.add_argument("--phi-scale", type=float, default=0.01, help="loss: e_phi scale [rad]")
    ap.add_argument("--effort", type=float, default=0.0, help="loss: stick-rate weight")
    ap.add_argument("--saturation", type=float, default=0.0, help="loss: stick-excess weight")
    ap.add_argument("--worst-p", type=float, default=1.0,
                    help="loss: batch power mean exponent (1 = mean, larger = soft max)")
    ap.add_argument("--robust", choices=("mean", "cvar"),
                    help="fresh uncertain batch each step (model spreads of "
                         "jaxemu.montecarlo.ScenarioDist); minimise its mean or CVaR")
    ap.add_argument("--alpha", type=float, default=0.9, help="CVaR level for --robust cvar")
    ap.add_argument("--checkpoint-every", type=int, default=25, help="steps between checkpoints")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-report", action="store_true", help="skip the final table and PNGs")
    return ap


def _config_from_args(a) -> TuneConfig:
    base = default_ranges(a.mode)
    ranges = Ranges(tuple(a.z0) if a.z0 else base.z0, tuple(a.phi0) if a.phi0 else base.phi0,
                    tuple(a.tf) if a.tf else base.tf, a.amax)
    options = {"inversion": a.inversion, "reference": a.reference, "saturate": not a.no_saturate}
    loss = LossConfig(a.z_scale, a.phi_scale, a.effort, a.saturation, a.worst_p)
    return TuneConfig(mode=a.mode, protocol=a.protocol, steps=a.steps, lr=a.lr, clip=a.clip,
                      batch=a.batch, grid=a.grid, ranges=ranges, loss=loss, options=options,
                      seed=a.seed, checkpoint_every=a.checkpoint_every, robust=a.robust,
                      alpha=a.alpha)


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    if a.float64:
        jax.config.update("jax_enable_x64", True)
    try:
        if a.resume:
            cfg = TuneConfig.from_dict(read_gains_file(a.out)["config"])
        else:
            cfg = _config_from_args(a)
    except (GainsFileError, ValueError, TypeError, KeyError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    robust = f", robust {cfg.robust}" + (f" alpha {cfg.alpha}" if cfg.robust == "cvar" else "")
    print(f"tuning mode {cfg.mode!r}, protocol {cfg.protocol!r}, {cfg.steps} steps, batch "
          f"{cfg.batch}{' (grid)' if cfg.grid else ''}{robust if cfg.robust else ''}, options "
          f"{cfg.options or '{}'} -> {a.out}", file=sys.stderr)
    try:
        payload = tune(cfg, a.out, resume=a.resume, progress=not a.no_progress)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (GainsFileError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not a.no_report:
        _report(cfg, payload, a.out)
    return 0


def _report(cfg: TuneConfig, payload: dict, out: str) -> None:
    from . import report
    tuned = je.Gains(*(payload["gains"][k] for k in je.Gains._fields))
    start = je.default_gains(cfg.mode)
    train = training_batch(cfg)
    ev = report.evaluation(cfg, train, start, tuned)
    print(report.format_table(ev))
    stem = os.path.splitext(out)[0]
    extra = {"evaluation": ev}
    if cfg.protocol == "paper":
        s1 = report.stage1_gains(payload)
        trials = report.paper_trials(cfg, {"start": start, "pid_on_trial1": s1, "tuned": tuned})
        extra["trials"] = trials
        for name, t in trials.items():
            print(f"{name:>14}: trial 1 max|e_z| {t['trial1']['max_ez']:.3g} m, trial 2 max|e_z| "
                  f"{t['trial2']['max_ez']:.3g} m (rms {t['trial2']['rms_ez']:.3g} m)")
    pngs = [report.plot_loss(payload["loss_history"], stem + "_loss.png",
                             f"{cfg.mode} mode, protocol {cfg.protocol}, options "
                             f"{cfg.options or '{}'}",
                             cfg.steps // 2 if cfg.protocol == "paper" else None),
            report.plot_worst(cfg, tuned, ev["worst_heldout"], stem + "_worst.png")]
    write_json_atomic(out, {**payload, **extra})
    print("wrote " + ", ".join([out] + pngs))
    print("gains: " + ", ".join(f"{k}={v:.6g}" for k, v in payload["gains"].items()))


if __name__ == "__main__":
    sys.exit(main())
