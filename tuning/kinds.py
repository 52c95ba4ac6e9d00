"""Scenario kinds of the tuner and the evaluator, by name (`--scenario landing|divert`).

The engine asks a scenario only for its parts and its landing check (`jaxemu.engine.scenario`).
The tuner and `tuning.evaluate` need more of a scenario family: its ranges in the config,
its training batch (random or grid), its fresh robust batch, its held-out set, its columns
(CSV, JSON and the worst case's record) and the reference it needs. A `ScenarioKind` holds
them; `register_kind` adds one, and the tuner, the report and evaluate look the kind up by
name (`scenario_kind`) or by a batch's class (`kind_of`): none of them branches on the class.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

import jaxemu as je
from jaxemu.scenarios.divert import DivertLanding, DivertRanges, divert_grid, sample_diverts

from . import batches

__all__ = ["ScenarioKind", "register_kind", "scenario_kind", "kind_of", "KINDS"]


@dataclasses.dataclass(frozen=True)
class ScenarioKind:
    """One scenario family. Callables: `train(key, n, ranges)` (the fixed random batch),
    `grid(ranges, n)` (a grid of about n), `heldout(ranges, train)` (never a training point),
    `robust(key, n, ranges, draw)` (the fresh batch of a robust step from its key; `draw` is
    the landing draw of `jaxemu.sample_scenarios` that also spreads the plants), and
    `from_columns(cols)` (a batch from NumPy columns named `columns`)."""
    name: str
    cls: type                       # the scenario's pytree class
    ranges_field: str               # the TuneConfig field holding its ranges
    ranges_type: type               # Ranges / DivertRanges (to_dict, from_dict)
    columns: tuple                  # the scenario's columns, in CSV / JSON order
    required_reference: str | None  # a divert has no desired trajectory: "spacecraft"
    train: Callable[..., Any]
    grid: Callable[..., Any]
    heldout: Callable[..., Any]
    robust: Callable[..., Any]
    from_columns: Callable[..., Any]
    plot: Callable[..., Any]        # plot(rollout, scenario, case, mode, path) -> path

    def to_columns(self, batch) -> dict:
        """The batch's columns as flat float64 NumPy arrays."""
        shape = batch.shape
        return {k: np.broadcast_to(np.asarray(getattr(batch, k), float), shape).reshape(-1)
                for k in self.columns}


#: Registered kinds by name.
KINDS: dict[str, ScenarioKind] = {}


def register_kind(kind: ScenarioKind) -> None:
    KINDS[kind.name] = kind


def scenario_kind(name: str) -> ScenarioKind:
    if name not in KINDS:
        raise ValueError(f"scenario must be one of {tuple(KINDS)}, got {name!r}")
    return KINDS[name]


def kind_of(batch) -> ScenarioKind:
    for kind in KINDS.values():
        if isinstance(batch, kind.cls):
            return kind
    raise TypeError(f"no scenario kind for a {type(batch).__name__} (registered: "
                    f"{', '.join(k.cls.__name__ for k in KINDS.values())})")


def _landing_grid(ranges, n):
    k = max(2, round(n ** (1 / 3)))
    return batches.grid_batch(ranges, (k, k, k))


def _landing_robust(key, n, ranges, draw):
    return je.landing_trajectory(draw.z0, draw.phi0, draw.tf)


def _landing_columns(cols):
    return je.landing_trajectory(cols["z0"], cols["phi0"], cols["tf"])


def _landing_plot(r, sc, case, mode, path):
    from jaxemu.io.plots import plot_rollout
    e = je.tracking_errors(r)
    title = (f"Worst held-out case with tuned gains ({mode} mode): z0 = {case['z0']:.0f} m, "
             f"phi0 = {case['phi0']:.3f} rad, tf = {case['tf']:.1f} s, "
             f"max|e_z| = {float(e.max_ez):.3g} m")
    return plot_rollout(r, path, title)


def _divert_plot(r, sc, case, mode, path):
    from jaxemu.io.plots import plot_divert
    e = je.tracking_errors(r)
    title = (f"Worst held-out divert with tuned gains: z0 = {case['z0']:.0f} m, tf = "
             f"{case['tf']:.1f} s, y1 = {case['y1']:.1f} m at t_div = {case['t_div']:.1f} s; "
             f"max|e_z| {float(e.max_ez):.3g} m, max|e_y| {float(e.max_ey):.3g} m")
    return plot_divert(r, sc, path, title)


def _divert_grid(ranges, n):
    k = max(2, round(n ** (1 / 4)))
    return divert_grid(ranges, (k, k, k, k))


def _divert_robust(key, n, ranges, draw):
    return sample_diverts(jax.random.fold_in(key, 1), jnp.arange(n), ranges)


def _divert_columns(cols):
    return DivertLanding(*(jnp.asarray(cols[k]) for k in ("z0", "tf", "y1", "t_div", "phi0")))


register_kind(ScenarioKind(
    "landing", je.Trajectory, "ranges", je.Ranges, ("z0", "phi0", "tf"), None,
    train=batches.random_batch, grid=_landing_grid, heldout=batches.heldout_batch,
    robust=_landing_robust, from_columns=_landing_columns, plot=_landing_plot))
register_kind(ScenarioKind(
    "divert", DivertLanding, "divert_ranges", DivertRanges, ("z0", "tf", "y1", "t_div", "phi0"),
    "spacecraft", train=batches.divert_batch, grid=_divert_grid,
    heldout=lambda ranges, train=None: batches.heldout_diverts(ranges), robust=_divert_robust,
    from_columns=_divert_columns, plot=_divert_plot))
