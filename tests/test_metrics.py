"""Metrics, masks and the failure check are defined once: the in-scan metrics, the stored
rollout's `tracking_errors` and the tuning loss agree, padded batches count exactly their own
samples, and failures come back as a status with the first failing step."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je
from tuning.loss import LossConfig, batch_loss, trajectory_losses

G = je.Gains(0.3, 0.05, 0.2, 3.0, 0.4, 1.0, 0.002, 0.05)     # saturates near the start


def test_mixed_tf_batch_counts_exactly_each_trajectorys_own_samples(x64, params):
    """For a padded batch of different tf, the full rollout's tracking_errors, the streaming
    metrics and the loss terms agree, and each equals the trajectory run alone (no padding):
    input step k counts iff k + 1 <= round(tf/dt)."""
    tf = np.array([1.5, 2.37, 3.0])
    tr = je.landing_trajectory(np.array([-30.0, -40.0, -25.0]), np.array([0.5, -0.6, 0.2]), tf)
    full = je.tracking_errors(je.simulate(tr, G, params, mode="feedback"))
    st = je.streaming_errors(tr, G, params, mode="feedback")
    for k in full._fields:
        np.testing.assert_allclose(np.asarray(getattr(st, k), float),
                                   np.asarray(getattr(full, k), float), rtol=1e-12, err_msg=k)
    assert float(np.max(full.saturated_fraction)) > 0.01 and float(np.max(full.mse_excess)) > 0
    for i, T in enumerate(tf):
        one = je.tracking_errors(je.simulate(je.landing_trajectory(tr.z0[i], tr.phi0[i], T), G,
                                             params, mode="feedback"))
        for k in ("rms_ez", "max_ez", "mse_stick_rate", "mse_excess", "saturated_fraction",
                  "min_thrust"):
            assert float(getattr(full, k)[i]) == pytest.approx(float(getattr(one, k)), rel=1e-9,
                                                               abs=1e-15), (k, T)
    cfg = LossConfig(effort=1e-3, saturation=10.0)
    _, aux = batch_loss(G, tr, params, cfg, mode="feedback", n_steps=300, options={})
    np.testing.assert_allclose(aux.per_trajectory, trajectory_losses(full, cfg), rtol=1e-12)
    # against the definition written out on the stored arrays of one trajectory
    r = je.simulate(je.landing_trajectory(tr.z0[1], tr.phi0[1], tf[1]), G, params,
                    mode="feedback")
    n = r.f1.shape[0]
    rate = np.diff(np.asarray(r.delta_coll), prepend=float(r.delta_coll[0])) / 0.01
    rate2 = np.diff(np.asarray(r.delta_roll), prepend=float(r.delta_roll[0])) / 0.01
    assert n == 237
    assert float(full.mse_stick_rate[1]) == pytest.approx(np.mean(rate**2 + rate2**2), rel=1e-9)


def test_nan_and_inf_gains_raise_naming_the_field(params):
    g = je.default_gains("feedback")
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(ValueError, match="gains.k_coll must be finite"):
            je.simulate(je.paper_trial(1), g._replace(k_coll=bad), params, mode="feedback")
    with pytest.raises(ValueError, match="gains.d1 must be finite"):
        je.monte_carlo(jax.random.PRNGKey(0), 4, g._replace(d1=float("nan")))


@pytest.mark.parametrize("name, bad", [("k_coll", float("nan")), ("k_coll", float("inf")),
                                       ("ki_roll", float("nan"))])
def test_a_traced_non_finite_gain_gives_status_non_finite_at_its_first_step(params, name, bad):
    tr = je.landing_trajectory(-30.0, 0.2, 2.0)
    g = je.default_gains("feedback")._replace(**{name: bad})
    st = jax.jit(lambda g: je.streaming_errors(tr, g, params, mode="feedback", n_steps=200))(g)
    assert int(st.status) == je.Status.NON_FINITE and bool(st.diverged)
    assert int(st.first_failure) == 0       # the sticks formed at step 0 are already non-finite
    r = jax.jit(lambda g: je.simulate(tr, g, params, mode="feedback", n_steps=200))(g)
    assert int(r.status) == je.Status.NON_FINITE and int(r.first_failure) == 0
    assert je.status_name(r.status) == "non-finite"


def test_first_failure_is_the_first_failing_step(params):
    """A controller that returns NaN from t = 0.5 s (step 50): the first non-finite command is at step
    50, and the rollout before it is untouched."""
    def late_nan(t, x, p):
        f = 0.5 * p.m_s * p.g_s + 0.0 * t
        return f, jnp.where(t >= 0.495, jnp.nan, f)
    tr = je.landing_trajectory(-30.0, 0.0, 2.0)
    r = je.simulate(tr, je.default_gains("feedback"), params, mode="feedback", controller=late_nan)
    assert int(r.status) == je.Status.NON_FINITE and int(r.first_failure) == 50
    assert np.all(np.isfinite(np.asarray(r.z_s[:51]))) and not np.isfinite(float(r.z_s[-1]))
    e = je.streaming_errors(tr, je.default_gains("feedback"), params, mode="feedback",
                            controller=late_nan)
    assert int(e.status) == je.Status.NON_FINITE and int(e.first_failure) == 50


def test_bounds_give_their_own_status(params):
    """Each bound gives its own status at the first step past it, recomputed from the stored
    states (roll) or from the closed form of the motion (position)."""
    bad = je.Gains(-50.0, 0.0, 0.0, -50.0, 0.0, 0.0, 0.0, 0.0)
    r = je.simulate(je.paper_trial(1), bad, params, mode="feedback", saturate=False)
    # the roll loop's negative gains throw the helicopter over within 0.25 s; its altitude
    # stays near 150 m, far inside the position bound, and nothing is non-finite by then
    assert int(r.status) == je.Status.ROLL_BOUND and bool(r.diverged)
    roll = np.maximum(np.abs(np.asarray(r.phi_h)), np.abs(np.asarray(r.phi_s)))
    k = int(np.argmax(roll > je.DIVERGE_ROLL))
    assert roll[k] > je.DIVERGE_ROLL and int(r.first_failure) == k == 25
    assert np.max(np.abs(np.asarray(r.z_h[:k + 1]))) <= je.DIVERGE_POSITION
    # position: equal thrusts of 250 m/s^2 net upward from 30 m at rest, no roll:
    # h(t) = 30 + 125 t^2 (RK4 is exact on it) passes 10 km first at step 894
    a = 250.0
    f = 0.5 * params.m_s * (a + params.g_s)
    up = lambda t, x, p: (f + 0.0 * t, f + 0.0 * t)
    r = je.simulate(je.landing_trajectory(-30.0, 0.0, 10.0), je.default_gains("feedback"),
                    params, mode="feedback", controller=up)
    kk = np.arange(1001)
    k = int(np.argmax(30.0 + 0.5 * a * (kk * 0.01) ** 2 > je.DIVERGE_POSITION))
    assert k == 894
    assert int(r.status) == je.Status.POSITION_BOUND and int(r.first_failure) == k
    assert je.status_name(r.status) == "position-bound"
    good = je.simulate(je.paper_trial(1), je.default_gains("feedback"), params, mode="feedback")
    assert int(good.status) == 0 and int(good.first_failure) == -1


def test_status_of_padded_samples_is_ignored(params):
    """Past a trajectory's own tf nothing counts, a failure there included."""
    def boom(t, x, p):
        f = 0.5 * p.m_s * p.g_s + 0.0 * t
        return f, jnp.where(t > 1.005, jnp.nan, f)
    tr = je.landing_trajectory(np.array([-20.0, -20.0]), 0.0, np.array([1.0, 2.0]))
    r = je.simulate(tr, je.default_gains("feedback"), params, mode="feedback", controller=boom)
    assert list(np.asarray(r.status)) == [0, je.Status.NON_FINITE]
    assert int(r.first_failure[1]) == 101
