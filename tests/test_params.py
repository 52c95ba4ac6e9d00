import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from jaxemu.core.params import FIELDS


def test_paper_constants_and_derived_values(params):
    p = params
    assert (p.m_s, p.ixx_s, p.arm, p.m_h, p.c_atm, p.k12, p.k13) == (350, 250, 1.2, 15, 60.6, 86, 8)
    assert p.k_nl == pytest.approx(0.0236581348557363, rel=1e-15)
    # docs/model.md section 8's derived figures from an outside implementation.
    assert float(p.theta_hover) == pytest.approx(0.108599, abs=5e-7)
    assert float(p.z_theta) == pytest.approx(117.0, rel=1e-12)
    assert float(p.theta_hover / (p.m_s * p.g_s)) == pytest.approx(3.16291e-5, rel=2e-6)
    assert math.isinf(p.f_min) and p.f_min < 0 and math.isinf(p.f_max)


def test_mars_preset():
    p = je.mars_params()
    assert (p.g_s, p.f_min, p.f_max) == (3.711, 0.0, 3000.0)
    assert je.mars_params(f_max=2000.0).f_max == 2000.0


@pytest.mark.parametrize("name", FIELDS)
def test_every_constant_is_overridable_by_name(name, params):
    value = getattr(params, name)
    new = value * 1.5 if math.isfinite(value) and value != 0 else 1.0
    if name in ("f_min", "coll_min", "roll_min", "f_max"):
        new = {"f_min": -5.0, "coll_min": -0.3, "roll_min": -0.2, "f_max": 5000.0}[name]
    if name == "feedforward":
        new = 0.0
    p = je.paper_params(**{name: new})
    assert getattr(p, name) == new


def test_k_nl_is_stored_not_derived():
    p = je.paper_params(c_atm=60.6 * 1.03)
    assert p.k_nl == je.paper_params().k_nl
    assert float(p.z_theta) == pytest.approx(117.0 * 1.03**3, rel=1e-12)


@pytest.mark.parametrize("kw, match", [
    ({"m_ss": 1.0}, "unknown Params field"),
    ({"m_s": 0.0}, "m_s must be > 0"),
    ({"m_h": -1.0}, "m_h must be > 0"),
    ({"ixx_s": 0.0}, "ixx_s must be > 0"),
    ({"arm": 0.0}, "arm must be non-zero"),
    ({"g_h": float("nan")}, "g_h must be a finite"),
    ({"c_atm": float("inf")}, "c_atm must be a finite"),
    ({"f_min": float("nan")}, "f_min must be a real"),
    ({"coll_min": 0.5}, "coll_min must be < params.coll_max"),
    ({"f_min": 10.0, "f_max": 5.0}, "f_min must be < params.f_max"),
    ({"k13": -1.0}, "k13 must be >= 0"),
])
def test_bad_values_raise_naming_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        je.paper_params(**kw)


def test_type_error_for_non_numbers():
    with pytest.raises(TypeError, match="m_s"):
        je.paper_params(m_s="heavy")


def test_params_is_a_pytree_that_vmaps_and_differentiates(params):
    leaves = jax.tree_util.tree_leaves(params)
    assert len(leaves) == len(FIELDS)
    batch = jax.tree_util.tree_map(lambda x: jnp.full((3,), x), params)
    batch = batch.replace(m_h=jnp.array([14.0, 15.0, 16.0]))
    th = jax.vmap(lambda p: p.theta_hover)(batch)
    assert th.shape == (3,) and th[0] < th[1] < th[2]
    g = jax.grad(lambda p: p.theta_hover)(params)
    assert isinstance(g, je.Params) and float(g.m_h) > 0


def test_batched_validation_is_elementwise(params):
    with pytest.raises(ValueError, match="m_h must be > 0"):
        params.replace(m_h=np.array([15.0, 0.0]))
