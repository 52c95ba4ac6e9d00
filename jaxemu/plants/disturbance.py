"""Disturbances of the closed loop (beyond the model contract; the model's model is undisturbed): gusts on the
helicopter and noise on the helicopter states the `feedback` law reads.

A disturbance is a component `init(key, params) -> state`,
`step(state, k, params) -> (state, DisturbanceSample | None)`; `k` is the step index. All
randomness comes from the explicit PRNG `key` given to `init`: sample k depends on the key and
on k alone.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from ..core.components import component, static
from .helicopter import Wind

__all__ = ["DisturbanceSample", "GustState", "NoDisturbance", "GustsAndNoise", "PlantDrift",
           "drift_profile"]


class DisturbanceSample(NamedTuple):
    """One step's disturbance: the wind at the helicopter, the sensor noise added to the
    helicopter altitude [m] and roll [rad] the emulator reads and, from `PlantDrift`, the
    helicopter's time-varying constants as factors (c_atm, k_nl) on its nominal ones (None:
    constant plant)."""
    wind: Wind
    noise_h: Any
    noise_phi: Any
    plant_scale: Any = None


class GustState(NamedTuple):
    gust: Any        # (2,) current vertical and lateral gust [m/s]
    key: Any         # PRNG key of the per-step draws


@component
class NoDisturbance:
    """Still air and exact measurements (the model's model)."""

    @property
    def needs_key(self) -> bool:
        return False

    def init(self, key, params):
        return ()

    def step(self, state, k, params):
        return state, None


@component
class GustsAndNoise:
    """First-order Gauss-Markov gusts, stationary from the start, and white Gaussian noise.

    tau [s]: gust time constant; std_w, std_v [m/s]: stationary standard deviations of the
    vertical and lateral gust; noise_h [m], noise_phi [rad]: standard deviations of the noise
    on the helicopter altitude and roll read by the `feedback` law; dt [s] (static): the step.
    Gust update over one step: g' = a g + sqrt(1 - a^2) std xi, a = exp(-dt / tau).
    """

    tau: Any = 2.0
    std_w: Any = 0.2
    std_v: Any = 0.2
    noise_h: Any = 0.0
    noise_phi: Any = 0.0
    dt: float = static(0.01)

    @property
    def needs_key(self) -> bool:
        return True

    def _std(self, dtype):
        return jnp.stack([jnp.asarray(self.std_w, dtype), jnp.asarray(self.std_v, dtype)])

    def init(self, key, params) -> GustState:
        dtype = jnp.result_type(float)
        k0, k1 = jax.random.split(key, 2)
        return GustState(jax.random.normal(k0, (2,), dtype) * self._std(dtype), k1)

    def step(self, state: GustState, k, params):
        dtype = state.gust.dtype
        a = jnp.exp(-self.dt / self.tau)
        b = jnp.sqrt(1.0 - a**2)
        xi = jax.random.normal(jax.random.fold_in(state.key, k), (4,), dtype)
        g = state.gust
        sample = DisturbanceSample(Wind(g[0], g[1]), self.noise_h * xi[2],
                                   self.noise_phi * xi[3])
        return GustState(a * g + b * self._std(dtype) * xi[:2], state.key), sample


def drift_profile(t, horizon):
    """s(t) = min(t / horizon, 1): the drift's shape, a ramp over the landing."""
    return jnp.clip(t / horizon, 0.0, 1.0)


@component
class PlantDrift:
    """A time-varying helicopter (beyond the model contract; the scenario adaptive emulation is for), on top
    of another disturbance `inner`:

        c_atm(t) = c_atm (1 + c_atm_drift s(t)),   k_nl(t) = k_nl (1 - thrust_sag s(t)),

    s = `drift_profile` (a ramp from 0 at t = 0 to 1 at t = horizon [s]). c_atm_drift [-]: the
    relative change of the atmospheric factor over the landing (density and temperature
    changing on the way down); thrust_sag [-]: the relative loss of rotor thrust at a given
    pitch (battery sag: the pack's voltage falls about linearly with the charge drawn at a
    constant hover current, and the rotor's thrust at a fixed pitch goes with the square of
    its speed, so with the voltage squared: a 2.5 % voltage drop gives a 5 % thrust sag).
    Only the helicopter plant sees these; the emulator keeps its model."""

    inner: Any = NoDisturbance()
    c_atm_drift: Any = 0.0
    thrust_sag: Any = 0.0
    horizon: Any = 30.0
    dt: float = static(0.01)

    @property
    def needs_key(self) -> bool:
        return self.inner.needs_key

    def init(self, key, params):
        return self.inner.init(key, params) if self.inner.needs_key else ()

    def step(self, state, k, params):
        state, d = self.inner.step(state, k, params)
        t = jnp.asarray(k).astype(jnp.result_type(float)) * self.dt
        s = drift_profile(t, self.horizon)
        scale = (1.0 + self.c_atm_drift * s, 1.0 - self.thrust_sag * s)
        if d is None:
            z = 0.0 * s
            d = DisturbanceSample(Wind(z, z), z, z)
        return state, d._replace(plant_scale=scale)
