"""jaxemu: a differentiable simulator of a Mars-lander emulator on a model helicopter.

Both plants and the emulation layer of "A Testbed for Mars Precision Landing Experiments by
Emulating Spacecraft Dynamics on a Model Helicopter" as pure JAX components composed into one
`lax.scan` (`jaxemu.engine.loop`): `jit`, `vmap` and `grad` go through the whole closed loop. See
docs/model.md. The flat API below re-exports the submodules' public names; no name shadows
a submodule.
"""
from .core.components import component, static, check_finite, register_pytree_dataclass
from .core.options import INVERSIONS, REFERENCES, OPTIONS, Options
from .core.params import Params, paper_params, mars_params, validate_params
from .core.integrate import rk4_step
from .control.trajectory import (Trajectory, landing_trajectory, paper_trial, TRIAL_1, TRIAL_2,
                         HeightSample, RollSample, HeldTrajectory)
from .plants.spacecraft import (SpacecraftState, SpacecraftOutput, Spacecraft, spacecraft_dynamics,
                         spacecraft_step, spacecraft_advance, thrust_to_wrench,
                         wrench_to_thrust, clip_thrust, spacecraft_acceleration_z)
from .plants.helicopter import (HelicopterState, Sticks, Wind, HelicopterInput, Helicopter,
                         helicopter_dynamics, helicopter_init, helicopter_step, rotor_thrust,
                         transfer_functions)
from .plants.kinematics import rotation_matrix, thrust_axis, euler_rates
from .plants.spacecraft3d import (SpacecraftState3D, SpacecraftOutput3D, Spacecraft3D,
                         spacecraft3d_dynamics, spacecraft3d_step, spacecraft3d_advance,
                         spacecraft3d_at_rest, thrust_to_wrench_3d, wrench_to_thrust_3d,
                         clip_thrust_3d, spacecraft3d_acceleration_z, TrajectoryController3D,
                         trajectory_controller_3d)
from .plants.helicopter3d import (HelicopterState3D, Sticks3D, Wind3D, HelicopterInput3D,
                         Helicopter3D, helicopter3d_dynamics, helicopter3d_init,
                         helicopter3d_step)
from .control.trajectory3d import (Trajectory3D, HeldTrajectory3D, landing_trajectory_3d,
                                   PitchSample, YawSample)
from .emulation.laws3d import (Gains3D, LawInput3D, PaperLaw3D, LiteralLaw3D, FeedbackLaw3D,
                               LAWS3D, register_law_3d, default_gains_3d, make_law_3d)
from .emulation.inversion3d import reference_sticks_3d, field_reference_sticks_3d
from .emulation.layer3d import EmulationLayer3D, LayerInput3D
from .plants.pair3d import SpatialPair
from .engine.loop3d import SpatialLoop
from .engine.metrics3d import TrackingErrors3D
from .engine.observers3d import Rollout3D, SaveRollout3D, SaveMetrics3D
from .engine.simulation3d import landing_loop_3d
from .control.controller import (TrajectoryController, FunctionController, trajectory_controller,
                         as_controller, closed_loop_field, LoopPoint)
from .plants.disturbance import NoDisturbance, GustsAndNoise, DisturbanceSample, PlantDrift
from .emulation.emulator import (Gains, emulator_scalings, EmulatorState, EmulatorOutput,
                                 PIDState, emulator_init)
from .emulation.laws import (MODES, LawInput, PaperLaw, LiteralLaw, FeedbackLaw, LAWS,
                             register_law, default_gains, make_law, EmulatorInput, emulator_step)
from .emulation.inversion import (reference_sticks, theta_reference, field_reference_sticks,
                        spacecraft_reference_sticks)
from .emulation.layer import EmulationLayer, LayerInput
from .engine.metrics import TrackingErrors, Status, status_name, tracking_errors, DIVERGE_POSITION, DIVERGE_ROLL
from .engine.observers import Rollout, SaveRollout, SaveMetrics, SaveEvery, StepRecord
from .engine.loop import ClosedLoop, LoopState, rollout
from .engine.simulation import simulate, streaming_errors, n_steps_for, landing_loop, StreamedErrors
from .scenarios.landing import spacecraft_init, Ranges, feasible, ScenarioDist, mars_dist, DriftRanges
from .scenarios.landing3d import ScenarioDist3D
from .scenarios.divert import (DivertLanding, divert_landing, divert_feasible, DivertRanges,
                     sample_diverts, landing_report, read_scenarios, V_ENV, divert_refusal,
                     within_envelope, check_diverts)
from .control.guidance import DivertGuidance
from .scenarios.divert3d import (DivertLanding3D, divert_landing_3d, divert3d_feasible,
                                 divert3d_refusal, check_diverts_3d, DivertRanges3D,
                                 sample_diverts_3d, divert3d_grid, LandingReport3D,
                                 landing_report_3d, read_scenarios_3d)
from .control.guidance3d import DivertGuidance3D, GuidanceState3D
from .emulation.inversion3d import position_reference_sticks_3d
from .core.options import TRACKS, TRIMS, LateralGains, DEFAULT_LATERAL
from .analysis.linear import LinearModel, linearize
from .analysis.stability import loop_margins
from .analysis.requirements import MarginRequirements
from .montecarlo import MonteCarloResult, monte_carlo, summarise_metrics
from .emulation.adaptation import ADAPTS, AdaptGains, DEFAULT_ADAPT
from .analysis.identification import identify, Identification

__all__ = [
    "component",
    "register_pytree_dataclass",
    "static",
    "check_finite",
    "INVERSIONS",
    "REFERENCES",
    "OPTIONS",
    "Options",
    "Params",
    "paper_params",
    "mars_params",
    "validate_params",
    "rk4_step",
    "Trajectory",
    "landing_trajectory",
    "paper_trial",
    "TRIAL_1",
    "TRIAL_2",
    "HeightSample",
    "RollSample",
    "HeldTrajectory",
    "SpacecraftState",
    "SpacecraftOutput",
    "Spacecraft",
    "spacecraft_dynamics",
    "spacecraft_step",
    "spacecraft_advance",
    "thrust_to_wrench",
    "wrench_to_thrust",
    "clip_thrust",
    "spacecraft_acceleration_z",
    "HelicopterState",
    "Sticks",
    "Wind",
    "HelicopterInput",
    "Helicopter",
    "helicopter_dynamics",
    "helicopter_init",
    "helicopter_step",
    "rotor_thrust",
    "transfer_functions",
    "rotation_matrix",
    "thrust_axis",
    "euler_rates",
    "SpacecraftState3D",
    "SpacecraftOutput3D",
    "Spacecraft3D",
    "spacecraft3d_dynamics",
    "spacecraft3d_step",
    "spacecraft3d_advance",
    "spacecraft3d_at_rest",
    "thrust_to_wrench_3d",
    "wrench_to_thrust_3d",
    "clip_thrust_3d",
    "spacecraft3d_acceleration_z",
    "TrajectoryController3D",
    "trajectory_controller_3d",
    "HelicopterState3D",
    "Sticks3D",
    "Wind3D",
    "HelicopterInput3D",
    "Helicopter3D",
    "helicopter3d_dynamics",
    "helicopter3d_init",
    "helicopter3d_step",
    "Trajectory3D",
    "landing_trajectory_3d",
    "PitchSample",
    "YawSample",
    "HeldTrajectory3D",
    "Gains3D",
    "LawInput3D",
    "PaperLaw3D",
    "LiteralLaw3D",
    "FeedbackLaw3D",
    "LAWS3D",
    "register_law_3d",
    "default_gains_3d",
    "make_law_3d",
    "reference_sticks_3d",
    "field_reference_sticks_3d",
    "EmulationLayer3D",
    "LayerInput3D",
    "SpatialPair",
    "SpatialLoop",
    "TrackingErrors3D",
    "Rollout3D",
    "SaveRollout3D",
    "SaveMetrics3D",
    "landing_loop_3d",
    "TrajectoryController",
    "FunctionController",
    "trajectory_controller",
    "as_controller",
    "closed_loop_field",
    "LoopPoint",
    "NoDisturbance",
    "GustsAndNoise",
    "DisturbanceSample",
    "PlantDrift",
    "Gains",
    "emulator_scalings",
    "EmulatorState",
    "EmulatorOutput",
    "PIDState",
    "emulator_init",
    "MODES",
    "LawInput",
    "PaperLaw",
    "LiteralLaw",
    "FeedbackLaw",
    "LAWS",
    "register_law",
    "default_gains",
    "make_law",
    "EmulatorInput",
    "emulator_step",
    "reference_sticks",
    "theta_reference",
    "field_reference_sticks",
    "spacecraft_reference_sticks",
    "EmulationLayer",
    "LayerInput",
    "LearnedFeedforward",
    "TrackingErrors",
    "Status",
    "status_name",
    "tracking_errors",
    "DIVERGE_POSITION",
    "DIVERGE_ROLL",
    "Rollout",
    "SaveRollout",
    "SaveMetrics",
    "SaveEvery",
    "StepRecord",
    "ClosedLoop",
    "LoopState",
    "rollout",
    "simulate",
    "streaming_errors",
    "n_steps_for",
    "landing_loop",
    "StreamedErrors",
    "spacecraft_init",
    "Ranges",
    "feasible",
    "ScenarioDist",
    "ScenarioDist3D",
    "mars_dist",
    "DriftRanges",
    "DivertLanding",
    "divert_landing",
    "divert_feasible",
    "V_ENV",
    "divert_refusal",
    "within_envelope",
    "check_diverts",
    "DivertRanges",
    "sample_diverts",
    "landing_report",
    "read_scenarios",
    "DivertGuidance",
    "DivertLanding3D",
    "divert_landing_3d",
    "divert3d_feasible",
    "divert3d_refusal",
    "check_diverts_3d",
    "DivertRanges3D",
    "sample_diverts_3d",
    "divert3d_grid",
    "LandingReport3D",
    "landing_report_3d",
    "read_scenarios_3d",
    "DivertGuidance3D",
    "GuidanceState3D",
    "position_reference_sticks_3d",
    "TRACKS",
    "TRIMS",
    "LateralGains",
    "DEFAULT_LATERAL",
    "LinearModel",
    "linearize",
    "loop_margins",
    "MarginRequirements",
    "MonteCarloResult",
    "monte_carlo",
    "summarise_metrics",
    "ADAPTS",
    "AdaptGains",
    "DEFAULT_ADAPT",
    "identify",
    "Identification",
]

__version__ = "0.2.0"


def __getattr__(name):
    """`LearnedFeedforward`, imported on first use (equinox loads only then)."""
    if name == "LearnedFeedforward":
        from .emulation.learned import LearnedFeedforward
        return LearnedFeedforward
    raise AttributeError(f"module 'jaxemu' has no attribute {name!r}")
