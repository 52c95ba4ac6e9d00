"""Model uncertainty from an identification: plants drawn from the identified mean and
covariance (multivariate normal) instead of the default uniform relative spreads of
`ScenarioDist` (`--spread identified` of Monte-Carlo and robust tuning).

The params file (docs/model.md section 12) gives the mean (its "params"), the free constants ("free"), their
absolute 1-sigma ("std") and correlation ("correlation"): cov = diag(std) C diag(std). A draw
is mean + L xi with L the Cholesky factor of cov and xi standard normal, from an explicit key.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..core.components import component, static
from ..core.params import Params

__all__ = ["IdentifiedSpread", "spread_from_file", "SPREADS"]

SPREADS = ("uniform", "identified")


@component
class IdentifiedSpread:
    """names (static): the free constants; mean (n,) their identified values; chol (n, n)
    the Cholesky factor of their covariance (absolute units)."""
    mean: Any
    chol: Any
    names: tuple = static(())

    def draw(self, key, params: Params) -> Params:
        """`params` with the free constants drawn from N(mean, cov) (traceable)."""
        xi = jax.random.normal(key, (len(self.names),), jnp.result_type(float))
        v = jnp.asarray(self.mean) + jnp.asarray(self.chol) @ xi
        return dataclasses.replace(params, **{n: v[i] for i, n in enumerate(self.names)})

    @property
    def cov(self):
        L = np.asarray(self.chol, float)
        return L @ L.T


def spread_from_file(payload: dict) -> IdentifiedSpread:
    """From a loaded params file (`paramsfile.load_params_file`); ValueError when it holds no
    identified spread (free, std and correlation)."""
    free, std, corr = payload.get("free"), payload.get("std"), payload.get("correlation")
    if not free or not std or corr is None or any(n not in std for n in free):
        raise ValueError("--spread identified needs a params file with 'free', 'std' and "
                         "'correlation' (python -m tuning.identify writes them)")
    s = np.array([float(std[n]) for n in free])
    C = np.asarray(corr, float)
    cov = np.outer(s, s) * C
    w, Q = np.linalg.eigh(0.5 * (cov + cov.T))
    cov = (Q * np.maximum(w, 0.0)) @ Q.T          # held directions: zero variance
    L = np.linalg.cholesky(cov + 1e-12 * np.max(np.abs(cov)) * np.eye(len(free)))
    mean = np.array([float(getattr(payload["params"], n)) for n in free])
    return IdentifiedSpread(mean, L, tuple(free))
