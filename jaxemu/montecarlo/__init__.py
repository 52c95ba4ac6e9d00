"""Monte-Carlo of the emulation error over initial conditions, model uncertainty, gusts and
sensor noise (`runner`), with its command line (`cli`, `python -m jaxemu.montecarlo`). The
scenario distribution lives in `jaxemu.scenarios.landing` (shared with the tuner's batches)."""
from ..scenarios.landing import (UNCERTAIN, Scenario, ScenarioDist, mars_dist, perturbed_params,
                         sample_scenarios)
from .runner import METRICS, MonteCarloResult, monte_carlo, summarise_metrics, worst

__all__ = ["ScenarioDist", "mars_dist", "MonteCarloResult", "monte_carlo", "sample_scenarios",
           "perturbed_params", "worst", "UNCERTAIN", "METRICS", "summarise_metrics",
           "Scenario"]
