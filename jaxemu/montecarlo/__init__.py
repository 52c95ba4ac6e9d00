"""Monte-Carlo of the emulation error over initial conditions, model uncertainty, gusts and
sensor noise (`runner`; 3-D landings: `runner3d`; what both share: `chunks`), with its command
line (`jaxemu.cli.montecarlo`, `python -m jaxemu.montecarlo`). The scenario distributions live
in `jaxemu.scenarios.landing` (shared with the tuner's batches) and
`jaxemu.scenarios.landing3d` (`ScenarioDist3D`)."""
from ..scenarios.landing import (UNCERTAIN, Scenario, ScenarioDist, mars_dist, perturbed_params,
                         sample_scenarios)
from ..scenarios.landing3d import UNCERTAIN_3D, ScenarioDist3D
from .runner import METRICS, METRICS_3D, MonteCarloResult, monte_carlo, summarise_metrics, worst

__all__ = ["ScenarioDist", "mars_dist", "MonteCarloResult", "monte_carlo", "sample_scenarios",
           "perturbed_params", "worst", "UNCERTAIN", "METRICS", "summarise_metrics",
           "Scenario", "ScenarioDist3D", "UNCERTAIN_3D", "METRICS_3D"]
