"""jaxemu: a differentiable simulator of a Mars-lander emulator on a model helicopter.

Both plants and the emulation layer of "A Testbed for Mars Precision Landing Experiments by
Emulating Spacecraft Dynamics on a Model Helicopter" as pure JAX step functions under
`lax.scan`: `jit`, `vmap` and `grad` go through the whole closed loop. See SPEC.md / README.
"""
from .params import Params, paper_params, mars_params, validate_params
from .integrate import rk4_step
from .trajectory import (Trajectory, landing_trajectory, paper_trial, TRIAL_1, TRIAL_2,
                         HeightSample, RollSample)
from .spacecraft import (SpacecraftState, SpacecraftOutput, spacecraft_dynamics, spacecraft_init,
                         spacecraft_step, spacecraft_advance, trajectory_controller,
                         thrust_to_wrench, wrench_to_thrust, clip_thrust,
                         spacecraft_acceleration_z)
from .helicopter import (HelicopterState, Sticks, helicopter_dynamics, helicopter_init,
                         helicopter_step, rotor_thrust, transfer_functions)
from .emulator import (Gains, default_gains, MODES, INVERSIONS, REFERENCES, reference_sticks,
                       spacecraft_reference_sticks,
                       theta_reference, emulator_scalings, EmulatorState, EmulatorInput,
                       EmulatorOutput, PIDState, emulator_init, emulator_step)
from .simulate import (Rollout, TrackingErrors, LoopState, simulate, tracking_errors,
                       n_steps_for, make_closed_loop_step, DIVERGE_POSITION, DIVERGE_ROLL)

__version__ = "0.1.0"
from .streaming import StreamedErrors, streaming_errors

_LAZY = {"ScenarioDist", "MonteCarloResult", "monte_carlo", "mars_dist", "summarise_metrics"}


def __getattr__(name):
    # jaxemu.montecarlo is imported on first use, so that `python -m jaxemu.montecarlo` does
    # not find it already imported (runpy's RuntimeWarning) when it runs as a script
    if name in _LAZY or name == "montecarlo":
        import importlib
        mc = importlib.import_module(".montecarlo", __name__)
        return mc if name == "montecarlo" else getattr(mc, name)
    raise AttributeError(f"module 'jaxemu' has no attribute {name!r}")
