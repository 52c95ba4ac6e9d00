import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je


@pytest.mark.parametrize("trial, a2, a3, b0, b1", [
    (1, 4.5, -0.3, np.pi / 10, -np.pi / 100),   # Eq. 13, 14
    (2, 2.25, -0.15, np.pi / 5, -np.pi / 50),   # Eq. 17
])
def test_paper_trials_have_the_papers_coefficients(x64, trial, a2, a3, b0, b1):
    tr = je.paper_trial(trial)
    c = tr.coefficients()
    np.testing.assert_allclose([c[2], c[3], c[4], c[5]], [a2, a3, b0, b1], rtol=1e-14)
    t = np.linspace(0.0, 10.0, 11)
    np.testing.assert_allclose(tr.z(t), tr.z0 + a2 * t**2 + a3 * t**3, atol=1e-12)


@pytest.mark.parametrize("z0, zf, phi0, phif, tf", [(-150, 0, 0.3, 0, 10), (-40, -5, -0.6, 0.1, 7.5)])
def test_boundary_conditions_and_analytic_derivatives(x64, z0, zf, phi0, phif, tf):
    tr = je.landing_trajectory(z0, phi0, tf, zf=zf, phif=phif)
    h0, hf = tr.height(0.0), tr.height(float(tf))
    assert float(h0.h) == pytest.approx(-z0) and float(hf.h) == pytest.approx(-zf)
    assert abs(float(h0.dh)) < 1e-12 and abs(float(hf.dh)) < 1e-12
    assert float(tr.roll(0.0).phi) == pytest.approx(phi0)
    assert float(tr.roll(float(tf)).phi) == pytest.approx(phif, abs=1e-14)
    # analytic derivatives equal autodiff of the lower ones
    for t in (0.3, 2.0, 6.1):
        s = tr.height(t)
        for lo, hi in ((0, 1), (1, 2), (2, 3), (3, 4)):
            d = jax.grad(lambda u: tr.height(u)[lo])(t)
            assert float(d) == pytest.approx(float(s[hi]), rel=1e-12, abs=1e-12)
        assert float(jax.grad(lambda u: tr.roll(u).phi)(t)) == pytest.approx(float(tr.roll(t).dphi))


def test_broadcasting_and_batch_shape():
    tr = je.landing_trajectory(np.array([-100.0, -50.0, -30.0]), 0.1, 10.0)
    assert tr.shape == (3,) and tr.tf.shape == (3,)
    tr2 = je.landing_trajectory(np.zeros((2, 1)) - 60.0, np.zeros((1, 4)), 9.0)
    assert tr2.shape == (2, 4)


@pytest.mark.parametrize("kw, exc, match", [
    (dict(z0=np.zeros(3), phi0=np.zeros(2), tf=10.0), ValueError, "do not broadcast"),
    (dict(z0=-100.0, phi0=0.0, tf=0.0), ValueError, "tf must be > 0"),
    (dict(z0=-100.0, phi0=0.0, tf=np.array([5.0, -1.0])), ValueError, "tf must be > 0"),
    (dict(z0=float("nan"), phi0=0.0, tf=10.0), ValueError, "z0 must be finite"),
    (dict(z0="high", phi0=0.0, tf=10.0), TypeError, "z0"),
])
def test_bad_trajectories(kw, exc, match):
    with pytest.raises(exc, match=match):
        je.landing_trajectory(**kw)


def test_bad_trial():
    with pytest.raises(ValueError, match="trial"):
        je.paper_trial(3)
