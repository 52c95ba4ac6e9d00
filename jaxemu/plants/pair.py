"""The plant plug point (docs/engine.md): the spacecraft and the helicopter as one pair.

The rollout engine (`jaxemu.engine.loop`) names no plant's fields: it asks the pair for the
helicopter's initial state beside the spacecraft's, the thruster limits, what the stick law
measures, the helicopter's input and constants under a disturbance sample, and to advance
both plants. A new pair (another vehicle, another dimension) is a new component with these
methods; the engine is not edited.

    init_helicopter(x_s0, dh0, dphi0, params) -> x_h0
    clip(thrust, params) -> thrust               each thruster clipped to [f_min, f_max]
    measured(x_h, d) -> x_h                      the state the law reads (sensor noise)
    advance(x_s, x_h, thrust, sticks, d, params) -> (x_s1, x_h1)
"""
from __future__ import annotations

import dataclasses

from ..core.components import component
from ..core.params import Params
from .helicopter import Helicopter, HelicopterInput, Sticks
from .spacecraft import Spacecraft, clip_thrust

__all__ = ["PlanarPair"]


@component
class PlanarPair:
    """The planar spacecraft (docs/model.md section 2) and helicopter (section 3)."""
    spacecraft: Spacecraft = Spacecraft()
    helicopter: Helicopter = Helicopter()

    def init_helicopter(self, x_s0, dh0, dphi0, params: Params):
        """At rest at the spacecraft's altitude and lateral position plus dh0 [m], at its roll
        plus dphi0 [rad], collective at theta_hover (section 6)."""
        x_h = self.helicopter.init(x_s0.h + dh0, x_s0.phi + dphi0, params)
        return x_h._replace(y=x_h.y + x_s0.y)

    def clip(self, thrust, params: Params):
        return clip_thrust(*thrust, params)

    def measured(self, x_h, d):
        """The helicopter state the stick law reads: with a disturbance sample, its altitude and
        roll noise added."""
        if d is None:
            return x_h
        return x_h._replace(h=x_h.h + d.noise_h, phi=x_h.phi + d.noise_phi)

    def helicopter_params(self, params: Params, d) -> Params:
        """The helicopter's constants under a disturbance sample: a drifting one
        (`PlantDrift`) scales c_atm and k_nl by its plant_scale."""
        if d is None or d.plant_scale is None:
            return params
        return dataclasses.replace(params, c_atm=params.c_atm * d.plant_scale[0],
                                   k_nl=params.k_nl * d.plant_scale[1])

    def advance(self, x_s, x_h, thrust, sticks, d, params: Params):
        """Both plants over [t_k, t_k + dt] with their inputs held (RK4, section 6)."""
        u_h = Sticks(*sticks) if d is None else HelicopterInput(Sticks(*sticks), d.wind)
        x_s1, _ = self.spacecraft.step(x_s, thrust, params)
        x_h1, _ = self.helicopter.step(x_h, u_h, self.helicopter_params(params, d))
        return x_s1, x_h1
