"""The stick-law plug point (docs/model.md section 9): a law written outside the project
against the contract, the registry, gradients through a law's own numbers, bad laws."""
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je


class _PID(NamedTuple):
    i_h: Any
    i_phi: Any
    e_h: Any
    e_phi: Any
    k: Any


@je.component
class UserPID:
    """A PID on x_s.h - x_h.h and x_s.phi - x_h.phi added to ref_coll, ref_roll (the contract's
    example), written here without any of the project's PID code: its own state, its
    derivative started at step 0 without a kick (docs/model.md section 5)."""
    kp_h: float
    kd_h: float
    ki_h: float
    kp_phi: float
    kd_phi: float
    ki_phi: float

    def init(self, params, model):
        z = jnp.zeros((), jnp.result_type(float))
        return _PID(z, z, z, z, jnp.zeros((), jnp.int32))

    def step(self, s, obs):
        e_h = obs.x_s.h - obs.x_h.h
        e_phi = obs.x_s.phi - obs.x_h.phi
        i_h, i_phi = s.i_h + e_h * obs.dt, s.i_phi + e_phi * obs.dt
        first = s.k == 0
        de_h = jnp.where(first, 0.0, e_h - s.e_h)
        de_phi = jnp.where(first, 0.0, e_phi - s.e_phi)
        coll = obs.ref_coll + (self.kp_h * e_h + self.kd_h * de_h / obs.dt + self.ki_h * i_h)
        roll = obs.ref_roll + (self.kp_phi * e_phi + self.kd_phi * de_phi / obs.dt
                               + self.ki_phi * i_phi)
        return _PID(i_h, i_phi, e_h, e_phi, s.k + 1), (coll, roll)


FB = je.default_gains("feedback")        # d = d1 = 0


def _user(g=FB):
    return UserPID(g.k_coll, g.kd_coll, g.ki_coll, g.k_roll, g.kd_roll, g.ki_roll)


@pytest.mark.parametrize("opts", [{}, {"inversion": "coupled", "reference": "spacecraft"}])
def test_a_user_law_reproduces_the_feedback_law(x64, params, opts):
    """Tolerance 1e-12 m: the same arithmetic in another order."""
    tr = je.landing_trajectory(-120.0, 0.4, 8.0)
    a = je.simulate(tr, FB, params, mode="feedback", **opts)
    b = je.simulate(tr, None, params, mode=_user(), **opts)
    for f in ("z_h", "phi_h", "y_h", "delta_coll", "delta_roll"):
        np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=0, atol=1e-12, err_msg=f)
    assert float(je.tracking_errors(a).max_ez) > 1e-4      # the PID did work


def test_a_user_law_runs_in_monte_carlo_and_a_divert(params):
    res = je.monte_carlo(jax.random.PRNGKey(0), 8, None, mode=_user(), chunk=8, warmup=False)
    ref = je.monte_carlo(jax.random.PRNGKey(0), 8, FB, mode="feedback", chunk=8, warmup=False)
    np.testing.assert_allclose(res.metrics["max_ez"], ref.metrics["max_ez"], rtol=1e-4)
    d = je.DivertLanding(-40.0, 10.0, 5.0, 1.0)
    r = je.simulate(d, None, params, mode=_user(), reference="spacecraft", inversion="coupled")
    assert float(je.tracking_errors(r).max_ez) < 0.5


def test_a_named_law_registers_like_the_built_in_ones(x64, params):
    try:
        je.register_law("user-pid", lambda g: _user(g), FB)
        tr = je.landing_trajectory(-60.0, 0.2, 3.0)
        a = je.simulate(tr, FB, params, mode="user-pid")
        b = je.simulate(tr, FB, params, mode="feedback")
        np.testing.assert_allclose(a.z_h, b.z_h, rtol=0, atol=1e-12)
        assert je.default_gains("user-pid") == FB
    finally:
        je.LAWS.pop("user-pid", None)


def test_the_gradient_reaches_a_laws_own_numbers(x64, params):
    """d max_ez / d kp_h against a central difference (rel 1e-5)."""
    tr = je.landing_trajectory(-60.0, 0.3, 3.0)

    def f(kp):
        law = UserPID(kp, FB.kd_coll, FB.ki_coll, FB.k_roll, FB.kd_roll, FB.ki_roll)
        return je.streaming_errors(tr, None, params, mode=law).rms_ez

    vg = jax.jit(jax.value_and_grad(f))       # the gradient and the values, one program
    g = vg(0.1)[1]
    h = 1e-5
    fd = (vg(0.1 + h)[0] - vg(0.1 - h)[0]) / (2 * h)
    assert float(g) == pytest.approx(float(fd), rel=1e-5)
    assert abs(float(g)) > 0


class _NotAPytree:
    def init(self, params, model):
        return ()

    def step(self, s, obs):
        return s, (obs.ref_coll, obs.ref_roll)


@pytest.mark.parametrize("mode, exc, match", [
    ("nope", ValueError, "mode must be one of"),
    (_NotAPytree(), TypeError, "not a JAX pytree"),
    (3, TypeError, "stick-law object"),
    (UserPID(np.nan, 0.0, 0.0, 1.0, 0.0, 0.0), ValueError, "kp_h must be finite"),
])
def test_bad_laws_are_refused_before_compiling(params, mode, exc, match):
    with pytest.raises(exc, match=match):
        je.simulate(je.paper_trial(1), FB, params, mode=mode)


def test_position_tracking_needs_a_law_that_closes_its_loop(params):
    d = je.DivertLanding(-40.0, 10.0, 5.0, 1.0)
    with pytest.raises(ValueError, match="closes its loop"):
        je.simulate(d, je.default_gains(), params, mode="paper", reference="spacecraft",
                    inversion="coupled", track="position")
