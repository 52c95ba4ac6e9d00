"""The tuning loop: Adam (optax, on the `Gains` pytree) on `jax.value_and_grad` of the loss
through the whole closed loop, a guard that rejects failed steps, checkpoints in the gains
file and bit-exact resume. The gains' scales (Adam works on gains / scales): the loss
curvature's at the start, sqrt(L0 / |H_ii|) (`optim.curvature_scales`), or with
TuneConfig.scales "fixed" each gain's start value (`optim.gain_scales`); on resume the
checkpoint's.
"""
from __future__ import annotations

import functools
import signal
import sys

from tqdm import tqdm

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je
from jaxemu.io.gainsfile import (GainsFileError, decode_tree, encode_tree, gains_payload,
                              read_gains_file, versions, write_json_atomic)
from jaxemu.analysis.requirements import margin_penalty

from .config import TuneConfig
from .loss import batch_loss, merged_numeric
from .learned import split_learned, start_network
from .optim import (ALL_MASK, D_MASK, PID_MASK, GuardState, adaptation_scales, all_finite,
                    curvature_scales, from_params, gain_scales, guarded_step, hessian_diagonal,
                    make_optimizer, step_size, to_theta, with_learned)

__all__ = ["tune", "training_batch", "robust_batch", "start_tree", "split_tree"]


def training_batch(cfg: TuneConfig):
    """The fixed training batch of cfg's scenario kind (`tuning.kinds`): random draws from
    its ranges, or a grid of about cfg.batch."""
    kind, ranges = cfg.kind, cfg.scenario_ranges
    if cfg.grid:
        return kind.grid(ranges, cfg.batch)
    return kind.train(jax.random.PRNGKey(cfg.seed), cfg.batch, ranges)


def start_tree(cfg: TuneConfig):
    """What is tuned, at its start: the `Gains` (default_gains(mode)), and with
    track="position" also the lateral gains ({"gains": ..., "lateral_gains": ...}), with
    adapt != "none" also the adaptation numbers `jaxemu.emulation.adaptation.TUNABLE` of that mode
    ({..., "adapt_gains": {name: value}})."""
    gains = je.default_gains(cfg.mode) if cfg.dims == 2 else je.default_gains_3d(cfg.mode)
    adapt = cfg.options.get("adapt", "none")
    if cfg.track != "position" and adapt == "none":
        return gains
    tree = {"gains": gains}
    if cfg.track == "position":
        lat = je.core.options.as_lateral_gains(cfg.options.get("lateral_gains"))
        tree["lateral_gains"] = je.LateralGains(*(float(v) for v in lat))
    if adapt != "none":
        from jaxemu.emulation.adaptation import TUNABLE, as_adapt_gains
        ag = as_adapt_gains(cfg.options.get("adapt_gains"))
        tree["adapt_gains"] = {f: float(getattr(ag, f)) for f in TUNABLE[adapt]}
    return tree


def split_tree(tree):
    """(Gains, numeric simulate options) of a tuned tree."""
    if isinstance(tree, (je.Gains, je.Gains3D)):
        return tree, {}
    return tree["gains"], {k: v for k, v in tree.items() if k != "gains"}


def _hashed(options: dict) -> tuple:
    """The options as a jit static argument: sorted items, dict values (lateral_gains,
    adapt_gains given in the configuration) as sorted item tuples."""
    return tuple(sorted((k, tuple(sorted(v.items())) if isinstance(v, dict) else v)
                        for k, v in options.items()))


def _unhashed(options) -> dict:
    return {k: dict(v) if k in ("lateral_gains", "adapt_gains") and isinstance(v, tuple)
            else v for k, v in dict(options).items()}


def _stages(cfg: TuneConfig, train):
    """[(first step, last step + 1, mask, batch)] of the protocol."""
    if cfg.protocol == "joint":
        return [(0, cfg.steps, ALL_MASK, train)]
    trial1 = je.landing_trajectory(np.array([je.TRIAL_1[0]]), np.array([je.TRIAL_1[1]]),
                                   np.array([je.TRIAL_1[2]]))
    half = cfg.steps // 2
    return [(0, half, PID_MASK, trial1), (half, cfg.steps, D_MASK, train)]


_STATIC = ("mode", "n_steps", "options", "loss", "batched", "margins", "margin_weight",
           "height_scales", "checkpoint")


def _loss(tree, batch, params, controller, *, mode, n_steps, options, loss, batched=False,
          margins=None, margin_weight=1.0, height_scales=(1.0,), checkpoint="auto"):
    """The loss of a tuned tree (`start_tree`). `params` is a (plant, model) pair when
    `batched` (one plant per trajectory). With `margins`, the margin penalty of the nominal
    model's loops is added. `checkpoint`: `batch_loss`'s rematerialisation segment."""
    gains, numeric = split_tree(tree)
    options = _unhashed(options)
    plant, model = params if batched else (params, None)
    value, aux = batch_loss(gains, batch, plant, loss, mode=mode, n_steps=n_steps,
                            options=dict(options), model=model, params_batched=batched,
                            controller=controller, numeric=numeric, checkpoint=checkpoint)
    if margins is not None:        # the PID's loops: a learned feed-forward is outside them
        nominal = model if batched else plant
        opts, loops = dict(options), split_learned(numeric)[0]
        value = value + margin_weight * margin_penalty(
            gains, nominal, margins, dt=opts.get("dt", je.OPTIONS["dt"]),
            height_scales=height_scales, options={**opts, **merged_numeric(opts, loops)})
    return value, jnp.any(aux.diverged)


@functools.partial(jax.jit, static_argnames=_STATIC)
def _value_and_grad(theta, scales, batch, params, controller, **static):
    f = lambda th: _loss(from_params(th, scales), batch, params, controller, **static)
    return jax.value_and_grad(f, has_aux=True)(theta)


@functools.partial(jax.jit, static_argnames=_STATIC + ("treedef",))
def _hessian_diagonal(v0, batch, params, controller, treedef=None, **static):
    treedef = jax.tree_util.tree_structure(je.default_gains()) if treedef is None else treedef
    static = {**static, "checkpoint": None}   # forward over forward: no residuals to save
    f = lambda v: _loss(jax.tree_util.tree_unflatten(treedef, [v[i] for i in range(v.shape[0])]),
                        batch, params, controller, **static)[0]
    return hessian_diagonal(f, v0)


def _static(cfg: TuneConfig, batch, batched: bool = False) -> dict:
    """The compile-time part of the loss: module-level jits are reused across runs."""
    tf_max = cfg.tf_max if batched else batch.tf
    return dict(mode=cfg.mode, n_steps=je.n_steps_for(tf_max, cfg.dt),
                options=_hashed(cfg.options), loss=cfg.loss, batched=batched,
                margins=cfg.margins, margin_weight=cfg.margin_weight,
                height_scales=cfg.height_scales)


def _objective(cfg: TuneConfig, batch, scales, params, controller):
    """theta -> ((loss, any failed), grad), jitted."""
    sc = jnp.asarray(scales, dtype=jnp.result_type(float))
    st = _static(cfg, batch)
    return lambda theta: _value_and_grad(theta, sc, batch, params, controller, **st)


def robust_batch(cfg: TuneConfig, step: int, params):
    """The fresh uncertain batch of `step`: scenarios of cfg's kind from its ranges
    (`ScenarioKind.robust`) and perturbed plant constants (`jaxemu.ScenarioDist`'s default
    spreads), from fold_in(seed, step)."""
    from jaxemu.scenarios.landing import ScenarioDist, perturbed_params, sample_scenarios
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), step)
    if cfg.dims == 3:
        return _robust_batch_3d(cfg, key, params)
    r = cfg.ranges
    dist = ScenarioDist(z0=r.z0, phi0=r.phi0, tf=r.tf, amax=r.amax)
    sc = sample_scenarios(key, jnp.arange(cfg.batch), dist)
    traj = cfg.kind.robust(key, cfg.batch, cfg.scenario_ranges, sc)
    if cfg.spread == "identified":
        spread = cfg.identified_spread()
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(key, 2), i))(
            jnp.arange(cfg.batch))
        plants = jax.vmap(lambda k: spread.draw(k, params))(keys)
    else:
        plants = jax.vmap(lambda s: perturbed_params(params, s))(sc.scale)
    return traj, (plants, params)


def _robust_batch_3d(cfg: TuneConfig, key, params):
    """`robust_batch` in 3-D (docs/3d.md): the planar draws of `sample_scenarios` and their
    3-D extras (`sample_extras_3d`: pitch0 and the 3-D constants' scales, from their own
    sub-stream) under `ScenarioDist3D`'s default spreads, over the 3-D landing ranges; the
    scenarios of cfg's 3-D kind (`ScenarioKind.robust`), the plants perturbed in both the
    planar and the 3-D constants."""
    from jaxemu.scenarios.landing import sample_scenarios
    from jaxemu.scenarios.landing3d import (Ranges3D, ScenarioDist3D, perturbed_plant_3d,
                                            sample_extras_3d)
    r = cfg.ranges3d if cfg.ranges3d is not None else Ranges3D()
    dist = ScenarioDist3D(z0=r.z0, phi0=r.phi0, tf=r.tf, amax=r.amax, pitch0=r.pitch0)
    sc = sample_scenarios(key, jnp.arange(cfg.batch), dist)
    ex = sample_extras_3d(sc, dist)
    traj = cfg.kind.robust(key, cfg.batch, cfg.scenario_ranges, (sc, ex))
    plants = jax.vmap(lambda s, e: perturbed_plant_3d(params, s, e))(sc.scale, ex.scale)
    return traj, (plants, params)


def _robust_objective(cfg: TuneConfig, scales, params, controller):
    """(theta, step) -> ((loss, any failed), grad) on the fresh batch of that step."""
    sc = jnp.asarray(scales, dtype=jnp.result_type(float))
    traj0, _ = robust_batch(cfg, 0, params)
    st = _static(cfg, traj0, batched=True)

    def vg(theta, step):
        traj, pm = robust_batch(cfg, step, params)
        return _value_and_grad(theta, sc, traj, pm, controller, **st)
    return vg


class _Progress:
    """The tuner's progress bar (tqdm) on stderr: loss, best loss and rejected steps."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled, self.bar = total, enabled, None

    def __call__(self, k: int, loss: float, best: float, rejected: int):
        if not self.enabled:
            return
        if self.bar is None:
            self.bar = tqdm(total=self.total, initial=k, unit="step", file=sys.stderr)
        else:
            self.bar.update(k - self.bar.n)
        self.bar.set_postfix(loss=f"{loss:.4g}", best=f"{best:.4g}", rejected=rejected)
        if k >= self.total:
            self.bar.close()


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
    gains, numeric = split_tree(from_params(best_theta, scales))
    numeric, net = split_learned(merged_numeric(cfg.options, numeric))
    as_dict = lambda v: v._asdict() if hasattr(v, "_asdict") else v
    options = {**cfg.options, **{k: {f: float(x) for f, x in as_dict(v).items()}
                                 for k, v in numeric.items()}}
    if "adapt_gains" in options:          # the file records every adaptation number
        from jaxemu.emulation.adaptation import as_adapt_gains
        options["adapt_gains"] = {f: float(x) for f, x in
                                  as_adapt_gains(options["adapt_gains"])._asdict().items()}
    if net is not None:                   # the trained feed-forward, in its JSON form
        options["learned"] = net.to_json()
    ckpt = {"step": step, "stage": stage, "done": done, "theta": encode_tree(state.theta),
            "opt_state": encode_tree(state.opt_state), "loss": float(state.loss),
            "grad": encode_tree(state.grad), "best_loss": best_loss,
            "best_theta": encode_tree(best_theta), "scales": [float(s) for s in scales],
            "stage1_theta": None if stage1_theta is None else encode_tree(stage1_theta)}
    extra = {"scenario": {"kind": cfg.scenario, "ranges": cfg.scenario_ranges.to_dict()}}
    return gains_payload(cfg.mode, gains, options, **extra,
                         protocol=cfg.protocol, loss_history=history, config=cfg.to_dict(),
                         seed=cfg.seed, versions=versions(), rejected_steps=rejected,
                         x64=bool(jax.config.jax_enable_x64), checkpoint=ckpt)


def tune(cfg: TuneConfig, out: str, *, resume: bool = False, progress: bool = True,
         stop_after: int | None = None, wrap_value_and_grad=None, params=None,
         controller=None) -> dict:
    """Run (or resume) the tuning described by `cfg`, writing the gains file `out`.

    stop_after: stop after this many steps of this call (leaving a checkpoint), as an
    interruption would. wrap_value_and_grad: a function wrapping the jitted value-and-grad (for
    tests that plant a failure). params: the plants' (and the emulator's) constants (default
    cfg.params(): the config's model, else `paper_params()`). controller: replaces Eq. 6 in every training rollout (any controller of
    `jaxemu.control.controller`; not stored in the file: pass it again on resume). Returns the final
    payload. Ctrl-C or SIGTERM during the steps writes a checkpoint and raises
    KeyboardInterrupt; before the first step nothing is written.
    """
    with _Stop():
        return _tune(cfg, out, resume=resume, progress=progress, stop_after=stop_after,
                     wrap_value_and_grad=wrap_value_and_grad, params=params,
                     controller=je.as_controller(controller))


def _scales(cfg, prev, out, start, train, params, controller, treedef):
    """The gains' scales: the checkpoint's on resume, else cfg.scales' (module docstring)."""
    if prev is not None:
        if prev["schema_version"] < 2 or "checkpoint" not in prev:
            raise GainsFileError(f"--resume: {out} (schema_version {prev['schema_version']}) "
                                 f"holds no checkpoint this tuner can resume; start a new run")
        return np.asarray(prev["checkpoint"]["scales"], float)
    if cfg.scales == "fixed":
        return gain_scales(cfg.mode, start)   # the adaptation's: their start values too
    # the curvature of the tracking loss alone: the margin penalty is zero or dominant
    # at the start, and its curvature says nothing of the size of a gain's effect (and
    # under hessian_diagonal's vmap its expm/eig/lax.map solves would become batched
    # LAPACK calls, which were seen to deadlock the CPU pool: jaxemu.core.linsolve)
    st = {**_static(cfg, train), "margins": None}
    scales = curvature_scales(
        None, start, cfg.mode,
        diag_fn=lambda v: _hessian_diagonal(v, train, params, controller, treedef=treedef,
                                            **st))
    return adaptation_scales(start, scales)


def _optimizers(cfg, stages, start, net):
    """One optimiser per stage; with a network, its weights get their own chain (`optim`)."""
    return [make_optimizer(cfg.lr, cfg.steps, cfg.clip, mask, learned_lr=cfg.learned_lr,
                           learned=None if net is None else (start, net),
                           freeze_gains=cfg.freeze_gains) for _, _, mask, _ in stages]


def _tune(cfg, out, *, resume, progress, stop_after, wrap_value_and_grad, params, controller):
    params = cfg.params() if params is None else je.validate_params(params)
    start, net0 = start_tree(cfg), start_network(cfg, params)
    treedef = jax.tree_util.tree_structure(start)
    train = training_batch(cfg)
    stages = _stages(cfg, train)
    opts = _optimizers(cfg, stages, start, net0)
    prev = read_gains_file(out) if resume else None
    scales = _scales(cfg, prev, out, start, train, params, controller, treedef)
    if cfg.robust:
        rvg = _robust_objective(cfg, scales, params, controller)
        current = {"step": 0}
        vgs = [lambda th: rvg(th, current["step"])]
    else:
        vgs = [_objective(cfg, b, scales, params, controller) for *_, b in stages]
    if wrap_value_and_grad is not None:
        vgs = [wrap_value_and_grad(v) for v in vgs]

    def enter_stage(s, theta):
        (loss, div), grad = vgs[s](theta)
        if not (bool(jnp.isfinite(loss)) and all_finite(grad)) or bool(div):
            raise ValueError(f"the starting gains of stage {s} give a non-finite loss or a "
                             f"diverged rollout (mode {cfg.mode!r})")
        return GuardState(theta, opts[s].init(theta), loss, grad)

    theta0 = with_learned(to_theta(start, scales), net0)
    if prev is not None:
        if TuneConfig.from_dict(prev["config"]) != cfg:
            raise ValueError(f"--resume: {out} was written by a different configuration")
        c = prev["checkpoint"]
        step, stage, rejected = c["step"], c["stage"], prev["rejected_steps"]
        zero = jnp.asarray(0.0, jnp.result_type(float))
        state = GuardState(decode_tree(c["theta"], theta0),
                           decode_tree(c["opt_state"], opts[stage].init(theta0)),
                           jnp.asarray(c["loss"], zero.dtype), decode_tree(c["grad"], theta0))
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
            state, accepted = guarded_step(opts[stage], state, vgs[stage])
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
