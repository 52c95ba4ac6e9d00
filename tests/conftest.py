import jax
import numpy as np
import pytest

import jaxemu as je


@pytest.fixture
def x64():
    """Run the test in float64 (the default elsewhere is float32)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(scope="session")
def params():
    return je.paper_params()


def feasible_grid(nz=6, nphi=5, ntf=5, z=(-300.0, -30.0), phi=(-np.pi / 5, np.pi / 5),
                  tf=(8.0, 20.0), amax=12.0):
    """z0, phi0, tf of a grid over the default ranges, feasible ones only (6|z0|/tf^2 <= amax)."""
    Z, P, T = np.meshgrid(np.linspace(*z, nz), np.linspace(*phi, nphi), np.linspace(*tf, ntf),
                          indexing="ij")
    Z, P, T = Z.ravel(), P.ravel(), T.ravel()
    ok = 6 * np.abs(Z) / T**2 <= amax
    return Z[ok], P[ok], T[ok]
