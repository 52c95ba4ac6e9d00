"""Parameterisation of the gains, the optax optimiser on the `Gains` pytree, and the guarded
update.

The optimiser works on theta = gains / scale, a `Gains` pytree. The scale of gain i is
sqrt(L0 / |d2L/dg_i^2|) at the starting gains (the Hessian diagonal, by forward-over-reverse
autodiff): on the quadratic model, moving that gain alone by its scale raises the loss by
L0 / 2, so one unit of theta means the same in every coordinate. The starting gains
themselves are a poor scale: in `paper` mode k_roll = 1 while its scale is 2e-3, and `literal`
mode's gains span ~1e-5..1e2. Where the curvature is zero or not finite, a mode-specific
typical size is used instead. Frozen gains (the paper protocol's stages) are labelled for
`optax.multi_transform` and get zero updates.

With a learned feed-forward (`--learned mlp`, docs/learned.md) the optimiser's parameters are
{"theta": the scaled gains tree, "learned": the network} (`with_learned`): the weights are
already normalised by the network's fixed scales and are not rescaled; they get their own Adam
chain and step size (`learned_step_size`), and the gains may be frozen.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxemu as je

__all__ = ["FALLBACK_SCALES", "gain_scales", "curvature_scales", "adaptation_scales", "hessian_diagonal", "to_theta",
           "from_theta", "make_optimizer", "flat", "step_size", "scale_step_size", "GuardState",
           "guarded_step", "PID_MASK", "D_MASK", "ALL_MASK", "all_finite", "with_learned",
           "from_params", "FALLBACK_SCALES_3D"]

#: Typical size of each gain per mode, used where the curvature gives no scale.
FALLBACK_SCALES = {
    "paper": je.Gains(1.0, 0.01, 1.0, 1.0, 0.01, 1.0, 1e-3, 0.1),
    "feedback": je.Gains(0.1, 0.04, 0.05, 1.0, 0.2, 0.5, 1e-3, 0.01),
    "literal": je.Gains(3e-5, 3e-6, 3e-5, 1e-4, 4e-4, 1e-4, 1e-3, 0.1),
}

#: The same for the 3-D gains (docs/3d.md): each channel's PID as its planar counterpart
#: (the roll channel's for pitch and yaw), d, d1, d2.
FALLBACK_SCALES_3D = {
    "paper": je.Gains3D(1.0, 0.01, 1.0, 1.0, 0.01, 1.0, 1.0, 0.01, 1.0, 1.0, 0.01, 1.0, 1e-3,
                        0.1, 0.1),
    "feedback": je.Gains3D(0.1, 0.04, 0.05, 1.0, 0.2, 0.5, 1.0, 0.2, 0.5, 1.0, 0.2, 0.5, 1e-3,
                           0.01, 0.01),
    "literal": je.Gains3D(3e-5, 3e-6, 3e-5, 1e-4, 4e-4, 1e-4, 1e-4, 4e-4, 1e-4, 1e-4, 3e-4,
                          1e-4, 1e-3, 0.1, 0.1),
}

#: Which gains a stage trains (True) and freezes (False).
ALL_MASK = je.Gains(*[True] * 8)
PID_MASK = je.Gains(*[True] * 6, False, False)
D_MASK = je.Gains(*[False] * 6, True, True)


def _fallback(mode: str, start):
    """Typical sizes, leaf by leaf, of a start tree (Gains, or {"gains": Gains, ...})."""
    table = lambda g: FALLBACK_SCALES_3D if isinstance(g, je.Gains3D) else FALLBACK_SCALES
    if isinstance(start, (je.Gains, je.Gains3D)):
        return np.asarray(table(start)[mode], float)
    # the same dict, so that its leaves come in the start's own order (tree_leaves sorts keys)
    fb = {k: table(v)[mode] if k == "gains" else v for k, v in start.items()}
    return np.asarray(jax.tree_util.tree_leaves(fb), float)


def flat(tree) -> np.ndarray:
    """The leaves of a gains tree as a float64 vector (the order of `tree_leaves`)."""
    return np.asarray([float(x) for x in jax.tree_util.tree_leaves(tree)], float)


def gain_scales(mode: str, start) -> np.ndarray:
    fb = _fallback(mode, start)
    s = np.abs(flat(start))
    return np.where(s > 0, s, fb)


def hessian_diagonal(loss_of_gains, v0):
    """(L(v0), diag of the Hessian) of a scalar function of a gains vector: H_ii =
    d^2/dt^2 L(v0 + t e_i) at t = 0, forward over forward (two nested jvps, one vmap over
    the unit vectors). Forward mode needs no reverse pass through the rollout, so it
    compiles about half the program of a forward-over-reverse Hessian-vector product; the
    values agree to rounding. Traceable (jit it outside)."""
    def second(e):
        d1 = lambda v: jax.jvp(loss_of_gains, (v,), (e,))[1]
        return jax.jvp(d1, (v0,), (e,))[1]
    return loss_of_gains(v0), jax.vmap(second)(jnp.eye(v0.shape[0], dtype=v0.dtype))


def curvature_scales(loss_of_gains, start, mode: str, diag_fn=None) -> np.ndarray:
    """sqrt(L0 / |H_ii|) per gain (leaf of `start`, a Gains or a tree of them) at `start`
    (see the module docstring); `loss_of_gains` is a scalar function of the flat vector of
    the leaves (or pass a ready `diag_fn(v0) -> (L0, diag)`)."""
    v0 = jnp.asarray(flat(start), dtype=jnp.result_type(float))
    if diag_fn is None:
        diag_fn = jax.jit(lambda v: hessian_diagonal(loss_of_gains, v))
    l0, diag = diag_fn(v0)
    l0, diag = float(l0), np.asarray(diag, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.sqrt(l0 / np.abs(diag))
    fb = gain_scales(mode, start)
    return np.where(np.isfinite(w) & (w > 0), w, fb)


def adaptation_scales(start, scales):
    """The adaptation numbers' scales are their start values, not the loss curvature: on
    nominal landings the adaptation barely acts, the curvature is near zero, and its scale
    (sqrt(L0 / H_ii), thousands of rad/s for an observer bandwidth) would make one Adam step
    move a bandwidth by orders of magnitude."""
    if not isinstance(start, dict) or "adapt_gains" not in start:
        return scales
    scales = np.array(scales, float)
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(start)[0]]
    leaves = jax.tree_util.tree_leaves(start)
    for i, p in enumerate(paths):
        if p.startswith("['adapt_gains']"):
            scales[i] = abs(float(leaves[i]))
    return scales


def to_theta(gains, scales):
    """gains / scales, leaf by leaf, on the tree's structure (float dtype of the run)."""
    leaves, tdef = jax.tree_util.tree_flatten(gains)
    dt = jnp.result_type(float)
    return jax.tree_util.tree_unflatten(
        tdef, [jnp.asarray(float(g) / float(s), dtype=dt) for g, s in zip(leaves, scales)])


def from_theta(theta, scales):
    """theta * scales, leaf by leaf (traceable; `scales` a vector aligned with the leaves)."""
    leaves, tdef = jax.tree_util.tree_flatten(theta)
    return jax.tree_util.tree_unflatten(
        tdef, [t * jnp.asarray(scales[i], dtype=jnp.result_type(t))
               for i, t in enumerate(leaves)])


def with_learned(theta, net):
    """The optimiser's parameters: theta alone, or {"theta": theta, "learned": net}."""
    return theta if net is None else {"theta": theta, "learned": net}


def from_params(params, scales):
    """The tuned tree of the optimiser's parameters: `from_theta` of the gains part, and with
    a network {"gains": ..., other numbers..., "learned": net} (traceable)."""
    if not (isinstance(params, dict) and "learned" in params and "theta" in params):
        return from_theta(params, scales)
    tree = from_theta(params["theta"], scales)
    tree = {"gains": tree} if isinstance(tree, (je.Gains, je.Gains3D)) else dict(tree)
    return {**tree, "learned": params["learned"]}


def _scale_learned(learned_step_size):
    return optax.scale(learned_step_size)


def _adam(lr, steps, clip, name="step_size", fn=optax.scale):
    return optax.chain(
        optax.clip_by_global_norm(clip),
        optax.scale_by_adam(),
        optax.scale_by_schedule(optax.cosine_decay_schedule(1.0, max(steps, 1), alpha=0.05)),
        optax.inject_hyperparams(fn)(**{name: -lr}),
    )


def make_optimizer(lr: float, steps: int, clip: float, mask: je.Gains | None = None, *,
                   learned=None, learned_lr: float = 1e-3,
                   freeze_gains: bool = False) -> optax.GradientTransformation:
    """Adam with a cosine-decayed learning rate (to 5% at the end) and global-norm gradient
    clipping; with `mask`, the gains marked False are frozen (`optax.multi_transform`). The
    learning rate is `step_size` (injected, so the guard can lower it). With `learned` (the
    parameters' structure `with_learned(theta, net)`: pass `(theta, net)`), the network's
    weights get their own chain of the same kind, clipped on their own, with learning rate
    `learned_step_size` = learned_lr; `freeze_gains` gives the gains zero updates."""
    inner = _adam(lr, steps, clip)
    if learned is not None:
        theta, net = learned
        tm = jax.tree_util.tree_map
        labels = {"theta": tm(lambda _: "freeze" if freeze_gains else "train", theta),
                  "learned": tm(lambda _: "learned", net)}
        return optax.multi_transform(
            {"train": inner, "freeze": optax.set_to_zero(),
             "learned": _adam(learned_lr, steps, clip, "learned_step_size", _scale_learned)},
            labels)
    if mask is None or all(jax.tree_util.tree_leaves(mask)):
        return inner
    labels = jax.tree_util.tree_map(lambda m: "train" if m else "freeze", mask)
    return optax.multi_transform({"train": inner, "freeze": optax.set_to_zero()}, labels)


def step_size(opt_state) -> float:
    """The gains' learning rate (the network's when the gains are frozen)."""
    lr = optax.tree_utils.tree_get(opt_state, "step_size")
    if lr is None:
        lr = optax.tree_utils.tree_get(opt_state, "learned_step_size")
    return -float(lr)


def scale_step_size(opt_state, factor: float):
    """The same optimiser state with its learning rates multiplied by `factor`."""
    for name in ("step_size", "learned_step_size"):
        lr = optax.tree_utils.tree_get(opt_state, name)
        if lr is not None:
            opt_state = optax.tree_utils.tree_set(opt_state, **{name: lr * factor})
    return opt_state


class GuardState(NamedTuple):
    """The last accepted point: its theta (`Gains`), optimiser state, loss and gradient."""
    theta: Any
    opt_state: Any
    loss: Any
    grad: Any


def all_finite(tree) -> bool:
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree))


def guarded_step(opt, state: GuardState, value_and_grad, lr_cut: float = 0.5):
    """Propose theta' from the last accepted point; accept it when its loss and gradient are
    finite and no rollout failed, else keep the point and cut the learning rate.

    `value_and_grad(theta) -> ((loss, failed_any), grad)`. Returns (state, accepted).
    """
    updates, new_opt = opt.update(state.grad, state.opt_state, state.theta)
    cand = optax.apply_updates(state.theta, updates)
    (loss, failed), grad = value_and_grad(cand)
    ok = bool(jnp.isfinite(loss)) and all_finite(grad) and not bool(failed)
    if ok:
        return GuardState(cand, new_opt, loss, grad), True
    return state._replace(opt_state=scale_step_size(state.opt_state, lr_cut)), False
