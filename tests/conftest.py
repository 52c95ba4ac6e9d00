import os
import tempfile

import jax
import numpy as np
import pytest

import jaxemu as je

# One persistent XLA compilation cache per test run, shared by the xdist workers and the CLI
# subprocesses the tests start (many tests compile the same programs; the run id keeps runs
# apart, so a run never reuses an earlier run's programs).
_run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
_cache = os.path.join(tempfile.gettempdir(), f"jaxemu-test-xla-cache-{_run}")
os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
jax.config.update("jax_compilation_cache_dir", _cache)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def lapack_calls(hlo: str) -> list[str]:
    """The LAPACK custom calls of a lowered program's text (`jax.jit(f).lower(...).as_text()`);
    each line carries its `num_batch_dims` (batched ones were seen to deadlock the CPU pool)."""
    return [ln for ln in hlo.splitlines() if "custom_call @lapack" in ln]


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
