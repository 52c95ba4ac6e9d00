"""Linearisation of the composed step (stick law + helicopter) at hover, loop by loop: the
loops of docs/model.md section 13 with whatever the stick law carries besides the PID (the
adaptation's observers or estimator, beyond the model contract).

At hover (both crafts at rest at the same altitude, phi = 0, the spacecraft on its hover
thrust, every state of the stick law at its converged hover value: PID error 0, observers
and filters at rest, parameter estimates at their converged value 1, which the linearisation
holds: `_HOLD_LAW`) the step is linearised by `jax.jacfwd` with the loop broken at the
helicopter's stick input of one channel (the other channel closed):

    x_k+1 = A x_k + B u_k,   y_k = C x_k     (u: the stick the helicopter gets,
                                              y: the stick the law commands)

so L(z) = -C (zI - A)^-1 B and the closed loop is A + B C (u = y); its poles leave out
the states that drive nothing and that y does not read (`_loop_part`: e.g. the PID's integral
with ki = 0, an eigenvalue 1 no signal of the loop sees). The helicopter's lateral
states and the emulator's double integral are held (they neither see nor drive these loops,
and their integrators would read as marginal closed-loop poles). For adapt="none" this
reproduces `stability.loop_response` (tested).

Beyond the hover: `point=(x_h, layer_state)` linearises about any state of the helicopter and
the stick law (e.g. one taken from a rollout, with the estimator learning), the spacecraft
at rest at h0 on its hover thrust (exogenous to the loop), the broken channel's stick at the
value the law commands there (the operating point of the closed loop); `hold` replaces the mode's held
law states (`_HOLD_LAW`), e.g. `ESTIMATOR_FREE`: the parameter estimator (r, b, R and the
excitation statistics) in the linearisation. At a converged still hover the freezing rule
holds the estimates (their rows are the identity, a marginal pole no signal of the loop
drives), so the default holds them there; at an excited point, where the rule is open, the
estimates move with the loop and must be free (tests/test_adaptation.py: against central
differences of the composed step on the full state).
"""
from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from ..emulation.adaptation import converged_at_rest
from ..control.controller import LoopPoint, TrajectoryController, closed_loop_field
from ..emulation.emulator import Gains
from ..plants.helicopter import HelicopterState, Sticks, helicopter_step, trim_stick
from ..core.options import Options
from ..core.params import Params
from ..plants.spacecraft import SpacecraftState
from ..emulation.layer import EmulationLayer, LayerInput
from ..emulation.laws import FeedbackLaw
from ..control.trajectory import landing_trajectory
from .stability import (frequency_grid, loop_margins, margins_from_response, margins_of,
                        np_transfer, spectral_radius)

__all__ = ["composed_loop", "composed_response", "composed_margins", "composed_grid_margins",
           "margins_with_options", "ESTIMATOR_FREE"]

_HOLD_H = ("y", "v_y")
#: The stick law's states held in the linearisation, per adapt mode: the emulator's double
#: integral (i1, i2: it neither sees nor drives the loops), the states a mode does not use,
#: and for "parameters" the estimates and their information (frozen: in hover
#: the freezing rule holds them; a frozen-parameter analysis, sound while the forgetting
#: time is long against the loops' crossovers of 5-15 rad/s, which it does not constrain).
_HOLD_LAW = {"none": ("i1", "i2"),
             "disturbance": ("i1", "i2", "r", "b", "R", "ex", "filt"),
             "parameters": ("i1", "i2", "r", "b", "R", "ex", "obs_h", "obs_phi")}
#: `hold` for adapt="parameters" with the estimator free: only the double integral and the
#: observers this mode does not use (they stay where they are) held.
ESTIMATOR_FREE = ("i1", "i2", "obs_h", "obs_phi")


def _law(gains: Gains, params: Params, o: Options, dt: float, desired):
    """The emulation layer of the `feedback` law with the options' adaptation."""
    return EmulationLayer(FeedbackLaw(gains), params,
                          desired if o.reference == "desired" else None,
                          track_weight=o.track_weight, adapt_gains=o.adapt_gains,
                          inversion=o.inversion, reference=o.reference, track="attitude",
                          adapt=o.adapt, saturate=False, dt=dt)


def composed_loop(gains: Gains, loop: str, params: Params, *, options: dict | None = None,
                  dt: float = 0.01, h0: float = 100.0, point=None, hold=None):
    """(A, B, C) of `loop` ("height" | "roll") at hover, or about `point` = (x_h,
    layer_state) with the law states named in `hold` held (default: the mode's; module
    docstring); JAX arrays, differentiable in gains and params."""
    if loop not in ("height", "roll"):
        raise ValueError(f"loop must be 'height' or 'roll', got {loop!r}")
    opts = Options.make(**({} if options is None else dict(options)))
    if hold is not None:
        hold = tuple(str(h) for h in hold)
    if point is not None:
        x_h, st = point
        point = (HelicopterState(*x_h), st)
    return _composed_loop(gains, params, opts, point, loop=loop, dt=dt, h0=float(h0),
                          hold=hold)


@functools.partial(jax.jit, static_argnames=("loop", "dt", "h0", "hold"))
def _composed_loop(gains, params, options, point, *, loop, dt, h0, hold):
    dtype = jnp.result_type(float)
    z = jnp.zeros((), dtype)
    hover = landing_trajectory(-h0, 0.0, 10.0, zf=-h0)
    law = _law(gains, params, options, dt, hover)
    ctrl = TrajectoryController(hover)
    x_s = SpacecraftState(z + h0, z, z, z, z, z)
    f = 0.5 * params.m_s * params.g_s + z
    trim = trim_stick(params) + z
    x_h = HelicopterState(z + h0, z, z, z, params.theta_hover + z, z, z, z)
    if point is None:
        s0 = law.init(x_s, x_h, params)
        started = lambda t: jax.tree_util.tree_map(
            lambda a: jnp.ones_like(a) if a.dtype == bool else a, t)
        s0 = s0._replace(emulator=started(s0.emulator), law=started(s0.law))
        if law.adapt != "none":
            s0 = s0._replace(adapt=converged_at_rest(s0.adapt, law.model))
    else:
        x_h = HelicopterState(*(jnp.asarray(v, dtype) for v in point[0]))
        s0 = jax.tree_util.tree_map(
            lambda a: jnp.asarray(a, dtype) if jnp.issubdtype(jnp.asarray(a).dtype,
                                                               jnp.inexact) else a, point[1])
    paths = [jax.tree_util.keystr(pth) for pth, _ in jax.tree_util.tree_flatten_with_path(s0)[0]]
    leaves, tdef = jax.tree_util.tree_flatten(s0)
    real = [i for i, a in enumerate(leaves) if jnp.issubdtype(a.dtype, jnp.inexact)]
    hold = _HOLD_LAW[law.adapt] if hold is None else hold
    free_idx = [i for i in real if not any(paths[i].endswith("." + h) for h in hold)]
    sizes = [int(np.prod(leaves[i].shape)) for i in free_idx]
    keep_h = [i for i, n in enumerate(HelicopterState._fields) if n not in _HOLD_H]
    field = closed_loop_field(ctrl, (), params, dt)
    ch = 0 if loop == "height" else 1

    def unpack(v):
        xh = list(x_h)
        for j, i in enumerate(keep_h):
            xh[i] = v[j]
        out, o = list(leaves), len(keep_h)
        for i, n in zip(free_idx, sizes):
            out[i] = v[o:o + n].reshape(leaves[i].shape)
            o += n
        return HelicopterState(*xh), jax.tree_util.tree_unflatten(tdef, out)

    def pack(xh, s):
        lv = jax.tree_util.tree_leaves(s)
        return jnp.concatenate([jnp.stack([xh[i] for i in keep_h])]
                               + [jnp.ravel(lv[i]) for i in free_idx])

    def step(v, u):
        xh, s = unpack(v)
        inp = LayerInput(z + 1.0, x_s, xh, f, f, field, LoopPoint(x_s, ()))
        s1, out = law.step(s, inp, params)
        cmd = jnp.stack([out.coll, out.roll])
        applied = cmd.at[ch].set(trim * (1 - ch) + u)          # the broken channel: u
        xh1, _ = helicopter_step(xh, Sticks(applied[0], applied[1]), params, dt=dt)
        return pack(xh1, s1), cmd[ch] - trim * (1 - ch)

    v0 = pack(x_h, s0)
    # the operating stick: the one the law commands at the point (trim at the hover)
    u0 = z if point is None else step(v0, z)[1]
    A = jax.jacfwd(lambda v: step(v, u0)[0])(v0)
    B = jax.jacfwd(lambda u: step(v0, u)[0])(u0)[:, None]
    C = jax.jacfwd(lambda v: step(v, u0)[1])(v0)[None, :]
    return A, B, C


def composed_response(gains, loop, params, omega, *, options=None, dt=0.01, ss=None, **at):
    """L(exp(j w dt)) = -C (zI - A)^-1 B of the composed loop at the frequencies omega (`at`:
    composed_loop's h0, point, hold)."""
    A, B, C = composed_loop(gains, loop, params, options=options, dt=dt, **at) \
        if ss is None else ss
    z = jnp.exp(1j * jnp.asarray(omega) * dt)
    eye = jnp.eye(A.shape[0], dtype=z.dtype)
    # one unbatched LAPACK solve per frequency (lax.map, not vmap): batched LAPACK kernels
    # were seen to deadlock the CPU thread pool (`jaxemu.core.linsolve` says why; its LAPACK-free
    # solve is too slow to compile at n = 22). Under an outer vmap this is batched again.
    res = jax.lax.map(lambda zz: jnp.linalg.solve(zz * eye - A, B.astype(z.dtype)), z)
    return -jnp.einsum("j,wjk->w", C[0].astype(z.dtype), res)


def composed_margins(gains, loop, params, *, options=None, dt=0.01, **at) -> dict:
    """docs/model.md section 13's margins of the composed loop (refined crossings,
    `stability.margins_of`; `at`: composed_loop's h0, point, hold)."""
    A, B, C = (np.asarray(m, float) for m in composed_loop(gains, loop, params,
                                                           options=options, dt=dt, **at))
    poles = np.linalg.eigvals(_loop_part(A + B @ C, C))

    def resp(w):
        return -np_transfer(A, B, C, np.exp(1j * np.asarray(w) * dt))
    return margins_of(resp, poles, dt)


def _loop_part(M, C):
    """M without the states that drive nothing: a state whose column of M is zero but for
    its own entry and that the output does not read (e.g. the PID's integral with ki = 0,
    whose eigenvalue 1 no signal of the loop sees), repeatedly; exact zeros only."""
    keep = np.arange(M.shape[0])
    while True:
        sub = M[np.ix_(keep, keep)]
        off = sub - np.diag(np.diag(sub))
        idle = np.all(off == 0, axis=0) & (C[0, keep] == 0)
        if not idle.any() or idle.all():
            return sub
        keep = keep[~idle]


def composed_grid_margins(gains, loop, params, *, options=None, dt=0.01, omega=None):
    """`stability.grid_margins` of the composed loop (differentiable)."""
    A, B, C = composed_loop(gains, loop, params, options=options, dt=dt)
    w = jnp.asarray(frequency_grid(dt) if omega is None else omega)
    L = composed_response(gains, loop, params, w, dt=dt, ss=(A, B, C))
    return margins_from_response(L, w, spectral_radius(A + B @ C))


def margins_with_options(gains, loop, params, *, options=None, dt=0.01) -> dict:
    """The margins of `loop` for a gains file's options: `stability.loop_margins` (docs/model.md section 13)
    when adapt is "none", else the composed loop's (`composed_margins`)."""
    if options is None or options.get("adapt", "none") == "none":
        return loop_margins(gains, loop, params, dt=dt)
    return composed_margins(gains, loop, params, options=options, dt=dt)
