"""The three-dimensional plant pair (docs/model.md section 14), the plug point of
`jaxemu.plants.pair` with four sticks and five spacecraft inputs:

    init_helicopter(x_s0, dh0, dphi0, params) -> x_h0
    clip(thrust, params) -> (F1, F2, F3, F4, N)
    measured(x_h, d) -> x_h
    advance(x_s, x_h, thrust, sticks, d, params) -> (x_s1, x_h1)

A disturbance sample (`jaxemu.plants.disturbance`) is planar: its vertical and lateral gusts
are the wind's down (-w) and east (v) components, the north gust is 0; its altitude and roll
noise are added to the helicopter's -z and phi as measured.
"""
from __future__ import annotations

from ..core.components import component
from ..core.params import Params
from .helicopter3d import Helicopter3D, HelicopterInput3D, Sticks3D, Wind3D, helicopter3d_init
from .pair import PlanarPair
from .spacecraft3d import Spacecraft3D, clip_thrust_3d

__all__ = ["SpatialPair"]


@component
class SpatialPair:
    """The 3-D spacecraft (docs/model.md section 14) and the 3-D helicopter."""
    spacecraft: Spacecraft3D = Spacecraft3D()
    helicopter: Helicopter3D = Helicopter3D()

    def init_helicopter(self, x_s0, dh0, dphi0, params: Params):
        """At rest at the spacecraft's position (altitude plus dh0 [m]), its roll plus dphi0
        [rad], its pitch and yaw; collective at theta_hover (section 14)."""
        return helicopter3d_init(-x_s0.z + dh0, x_s0.phi + dphi0, x_s0.theta, params,
                                 x_s0.x, x_s0.y, x_s0.psi)

    def clip(self, thrust, params: Params):
        return tuple(clip_thrust_3d(thrust, params))

    def measured(self, x_h, d):
        if d is None:
            return x_h
        return x_h._replace(z=x_h.z - d.noise_h, phi=x_h.phi + d.noise_phi)

    def advance(self, x_s, x_h, thrust, sticks, d, params: Params):
        """Both plants over [t_k, t_k + dt] with their inputs held (RK4, section 6)."""
        u_h = Sticks3D(*sticks)
        if d is not None:
            u_h = HelicopterInput3D(u_h, Wind3D(0.0 * d.wind.w, d.wind.v, -d.wind.w))
        x_s1, _ = self.spacecraft.step(x_s, thrust, params)
        hp = PlanarPair().helicopter_params(params, d)
        x_h1, _ = self.helicopter.step(x_h, u_h, hp)
        return x_s1, x_h1
