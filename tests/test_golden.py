"""Nothing changed: float64 results of a fixed set of public calls against those written by the
commit before the plug-point redesign (`tests/golden_cases.py`, `tests/data/golden_v1.npz`).

Tolerance: |new - old| <= 1e-12 max(1, |old|) for every array (the redesign reorders no
arithmetic on the rollout path, so most agree bit for bit). Fails on any changed or missing
array, so a behaviour change must regenerate its case on purpose.

One exception, on purpose: the identification fit's numbers to 1e-10 max(1, |old|). Issue 17
passed the logs to the fit as arguments instead of constants folded into its program (one
compile serves every fit of the same shapes: the identification tests went from 318 s to
92 s), and XLA then rounds in another order; the standard deviations of the poorly
identified actuator constants (std ~20, a covariance of condition ~1e9) moved by 2e-12
relative, every estimate by less than 2e-13.
"""
import os

import numpy as np
import pytest

import golden_cases as gc

GOLDEN = os.path.join(os.path.dirname(__file__), "data", "golden_v1.npz")
GROUPS = {"rollouts": gc.rollouts, "divert": gc.divert_position, "adapt": gc.adaptive,
          "gusts": gc.gusts, "mc": gc.montecarlo, "ident": gc.identification}
PREFIX = {"rollouts": ("paper-", "literal-", "feedback-"), "divert": ("divert.",),
          "adapt": ("adapt-",), "gusts": ("gusts.",), "mc": ("mc.",), "ident": ("ident.",),
          "tune": ("tune.",)}
TOL = {"ident": 1e-10}          # see the module docstring; every other group 1e-12
#: The groups that hold 1e-12 only under the optimising compiler that wrote the arrays (the
#: tests' unoptimised one: f1 1.02e-11 N off in each, against 1e-12 x max(1, |f1|)), run
#: under it (conftest.py)
OPTIMISED = ("rollouts", "adapt", "gusts")


def _compare(new: dict, group: str):
    ref = np.load(GOLDEN)
    keys = sorted(k for k in ref.files if k.startswith(PREFIX[group]))
    assert keys, group
    assert sorted(new) == keys, set(new) ^ set(keys)
    for k in keys:
        a, b = np.asarray(new[k]), ref[k]
        assert a.shape == b.shape, (k, a.shape, b.shape)
        if b.dtype.kind == "b":
            np.testing.assert_array_equal(a, b, err_msg=k)
            continue
        b = b.astype(float)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=k)
        ok = ~np.isnan(b)
        tol = TOL.get(group, 1e-12) * np.maximum(1.0, np.abs(b[ok]))
        diff = np.abs(a.astype(float)[ok] - b[ok])
        assert np.all(diff <= tol), (k, float(diff.max()))


@pytest.mark.parametrize("group", [pytest.param(g, marks=pytest.mark.optimizing_compiler)
                                   if g in OPTIMISED else g for g in sorted(GROUPS)])
def test_public_calls_equal_the_pre_redesign_golden(group, x64):
    _compare(GROUPS[group](), group)


def test_five_tuner_steps_equal_the_pre_redesign_golden(tmp_path, x64):
    _compare(gc.tuner(str(tmp_path)), "tune")
