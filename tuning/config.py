"""`TuneConfig`: everything that determines a tuning run (stored in the gains file as
"config", compared on --resume)."""
from __future__ import annotations

import dataclasses
import math

import jaxemu as je
from jaxemu.core.options import check_options, options_diff
from jaxemu.emulation.laws import check_mode
from jaxemu.scenarios.divert import DivertRanges
from jaxemu.scenarios.landing3d import Ranges3D
from jaxemu.analysis.requirements import MarginRequirements

from .batches import default_ranges
from . import kinds3d  # noqa: F401  (registers the 3-D kinds)
from .kinds import KINDS, scenario_kind
from .learned import check_learned_config
from .loss import LossConfig

__all__ = ["TuneConfig", "PROTOCOLS", "SCENARIOS", "SCALES"]

PROTOCOLS = ("joint", "paper")
#: How the optimiser scales the gains (TuneConfig.scales).
SCALES = ("curvature", "fixed")
SCENARIOS = tuple(k for k in KINDS if not k.endswith("3d"))   # --scenario (tuning.kinds)
DIMS = (2, 3)


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """mode: stick law; protocol: "joint" (all eight gains on the batch) or "paper" (the six
    PID gains on trial 1 alone for the first half of the steps, then D and D1 on the batch);
    steps: optimiser steps; lr: Adam learning rate on the scaled gains; clip: global-norm
    gradient clip; batch: training trajectories; grid: a grid batch instead of random draws;
    ranges: `jaxemu.Ranges` of z0/phi0/tf (default per mode); loss: LossConfig; options:
    simulate keywords (only those that differ from their defaults are recorded); seed: PRNG
    seed of the batch; checkpoint_every: steps between checkpoints. robust: None, or "mean" /
    "cvar": draw a fresh batch each step (key fold_in(seed, step)) with the plant constants
    perturbed as in `jaxemu.ScenarioDist` (nominal emulator model) and minimise the mean or
    the CVaR at level `alpha` of the per-trajectory losses. margins: `MarginRequirements`
    (feedback mode only): the loss adds margin_weight times `jaxemu.analysis.stability.margin_penalty`
    of the nominal model's loops, at hover and at the heave gain cos(max |phi0|) of the most
    rolled landing of the ranges. scenario: "landing" (trajectories over `ranges`) or
    "divert" (divert landings over `divert_ranges`, docs/model.md section 11: reference="spacecraft"). With
    options track="position" the lateral gains (options "lateral_gains") are tuned too.
    model: a params file's content (docs/model.md section 12: "params", and "free", "std", "correlation" of an
    identification), the plants and the emulator's model (default: paper_params()); spread:
    "uniform" (ScenarioDist's relative spreads) or "identified" (plants drawn from the model's
    identified covariance) for --robust. learned: None, or "mlp": a learned feed-forward
    (docs/learned.md) of `learned_depth` hidden layers of `learned_width` units trained with
    the gains through the same loss, its own Adam step size `learned_lr`; freeze_gains: train
    the network alone (the gains, lateral gains and adaptation numbers stay at their start).
    dims: 2 (the plane) or 3 (docs/3d.md: `Gains3D`, the 3-D kinds "landing3d" over
    `ranges3d` (`jaxemu.scenarios.landing3d.Ranges3D`) and "divert3d" over `divert_ranges3d`).
    scales: how the gains are scaled for the optimiser: "curvature" (sqrt(L0 / |H_ii|) of the
    loss at the start, one second-order program compiled and run) or "fixed" (each gain's
    start value, `optim.gain_scales`: no such program; for short runs and quick checks).
    """
    mode: str = "paper"
    protocol: str = "joint"
    steps: int = 300
    lr: float = 0.1
    clip: float = 1.0
    batch: int = 64
    grid: bool = False
    ranges: je.Ranges | None = None
    loss: LossConfig = LossConfig()
    options: dict = dataclasses.field(default_factory=dict)
    seed: int = 0
    checkpoint_every: int = 25
    robust: str | None = None
    alpha: float = 0.9
    margins: MarginRequirements | None = None
    margin_weight: float = 1.0
    scenario: str = "landing"
    divert_ranges: DivertRanges | None = None
    model: dict | None = None
    spread: str = "uniform"
    learned: str | None = None
    learned_width: int = 32
    learned_depth: int = 2
    learned_lr: float = 1e-3
    freeze_gains: bool = False
    dims: int = 2
    ranges3d: object = None
    divert_ranges3d: object = None
    scales: str = "curvature"

    def __post_init__(self):
        if self.scales not in SCALES:
            raise ValueError(f"scales must be one of {SCALES}, got {self.scales!r}")
        if self.robust not in (None, "mean", "cvar"):
            raise ValueError(f"robust must be 'mean' or 'cvar', got {self.robust!r}")
        if not (isinstance(self.alpha, (int, float)) and 0 <= self.alpha < 1):
            raise ValueError(f"alpha must be in [0, 1), got {self.alpha!r}")
        if self.robust == "cvar" and self.loss.cvar_alpha != self.alpha:
            object.__setattr__(self, "loss", dataclasses.replace(self.loss, cvar_alpha=self.alpha))
        check_mode(self.mode)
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
        if self.margins is not None and not self.margins.any:
            object.__setattr__(self, "margins", None)
        if self.margins is not None and self.mode != "feedback":
            raise ValueError("margin constraints apply to the 'feedback' law only: in 'paper' "
                             "and 'literal' the PID closes no loop through the helicopter")
        if not (isinstance(self.margin_weight, (int, float)) and self.margin_weight > 0):
            raise ValueError(f"margin_weight must be > 0, got {self.margin_weight!r}")
        self._check_dims()
        kind = self.kind
        full = {**je.OPTIONS, **self.options}
        need = kind.required_reference
        if need is not None and full["reference"] != need:
            raise ValueError(f"{kind.name} scenarios have no desired trajectory to invert: "
                             f"they need --reference {need}")
        if self.protocol == "paper" and kind.name != "landing":
            raise ValueError(f"{kind.name} scenarios tune with protocol 'joint' (the paper "
                             "protocol's trial 1 is a landing)")
        if getattr(self, kind.ranges_field) is None:
            object.__setattr__(self, kind.ranges_field, kind.ranges_type())
        if full["adapt"] != "none" and self.protocol != "joint":
            raise ValueError("--adapt tunes its numbers with the gains: protocol 'joint' only")
        if full["track"] == "position" and self.mode != "feedback":
            raise ValueError("--track position needs --mode feedback")
        if self.spread not in ("uniform", "identified"):
            raise ValueError(f"spread must be 'uniform' or 'identified', got {self.spread!r}")
        if self.spread == "identified" and self.robust is None:
            raise ValueError("--spread identified draws the plants of --robust's fresh batches: "
                             "it needs --robust mean or --robust cvar")
        if self.spread == "identified" and not (self.model and self.model.get("std")):
            raise ValueError("--spread identified needs --params FILE with an identified "
                             "spread (std, correlation)")
        check_learned_config(self)
        object.__setattr__(self, "options", options_diff(check_options(dict(self.options))))

    def _check_dims(self):
        """dims 2 or 3; in 3-D (docs/3d.md) the options the 3-D tuner lacks are refused."""
        if isinstance(self.dims, bool) or self.dims not in DIMS:
            raise ValueError(f"dims must be 2 or 3, got {self.dims!r}")
        if self.dims == 2:
            if self.loss.psi_scale is not None:
                raise ValueError("--psi-scale is the 3-D yaw error's scale: it needs --dims 3")
            return
        opts = {**je.OPTIONS, **self.options}
        lacking = {"protocol 'paper' (its trial 1 is planar)": self.protocol != "joint",
                   "--spread identified (its covariance holds planar constants only)":
                       self.robust is not None and self.spread == "identified",
                   "--adapt": opts["adapt"] != "none",
                   "--trim measured": opts["trim"] != "model"}
        for what, given in lacking.items():
            if given:
                raise ValueError(f"{what} is not available with --dims 3 yet (docs/3d.md)")

    @property
    def dt(self) -> float:
        return self.options.get("dt", je.OPTIONS["dt"])

    def params(self):
        """The plants' (and the emulator's) Params of this run."""
        if self.model is None:
            return je.paper_params()
        from jaxemu.io.paramsfile import params_from_json
        return params_from_json(self.model["params"])

    def identified_spread(self):
        from jaxemu.scenarios.spread import spread_from_file
        return spread_from_file({**self.model, "params": self.params()})

    @property
    def track(self) -> str:
        return self.options.get("track", je.OPTIONS["track"])

    @property
    def kind(self):
        """The `tuning.kinds.ScenarioKind` of `scenario` in `dims` (3-D: "<scenario>3d")."""
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        return scenario_kind(self.scenario if self.dims == 2 else f"{self.scenario}3d")

    @property
    def scenario_ranges(self):
        """The ranges of the training scenarios (`ranges` or `divert_ranges`)."""
        return getattr(self, self.kind.ranges_field)

    @property
    def tf_max(self) -> float:
        return self.scenario_ranges.tf[1]

    @property
    def height_scales(self) -> tuple:
        """Heave-gain scales the margins must hold at: hover and the most tilted landing
        (cos(max|phi0|), in 3-D times cos(max|pitch0|))."""
        big = lambda r: max(abs(r[0]), abs(r[1]))
        c = math.cos(big(self.ranges.phi0))
        if self.dims == 3:          # a divert keeps the landing ranges here, as in the plane
            r = self.ranges3d if self.ranges3d is not None else Ranges3D()
            c = math.cos(big(r.phi0)) * math.cos(big(r.pitch0))
        return (1.0,) if c == 1.0 else (1.0, c)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for kind in KINDS.values():
            r = getattr(self, kind.ranges_field)
            if r is not None:
                d[kind.ranges_field] = r.to_dict()
        if self.dims == 2:          # a planar run's file stays as before the 3-D fields
            for k in ("dims", "ranges3d", "divert_ranges3d"):
                d.pop(k)
        if self.scales == "curvature":          # and as before the scales field
            d.pop("scales")
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TuneConfig":
        d = dict(d)
        if d.get("robust") is None and d.get("spread") == "identified":
            d["spread"] = "uniform"     # files from before that was refused: it was unused
        d["loss"] = LossConfig(**d["loss"])
        if d.get("margins") is not None:
            d["margins"] = MarginRequirements(**d["margins"])
        for kind in KINDS.values():
            if d.get(kind.ranges_field) is not None:
                d[kind.ranges_field] = kind.ranges_type.from_dict(d[kind.ranges_field])
        return cls(**d)
