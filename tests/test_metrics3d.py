"""3-D tracking metrics (docs/model.md sections 7 and 14) against a plain NumPy reduction of the
stored rollout's arrays, both executors (in the scan and on a stored `Rollout3D`), with a batch
of different tf so that the validity masks matter; the failure check against the first sample
past the bound found by NumPy."""
import jax.numpy as jnp
import numpy as np
import pytest

import jaxemu as je

COORDS = ("x", "y", "z", "phi", "theta", "psi")


@pytest.fixture(scope="module")
def batch():
    # 500 steps, as test_simulate3d's batch of two: the same rollout and metrics programs
    import jax
    with jax.enable_x64(True):
        p = je.paper_params()
        tr = je.landing_trajectory_3d(jnp.array([-40.0, -25.0]), jnp.array([0.3, -0.2]),
                                      jnp.array([-0.2, 0.25]), jnp.array([5.0, 3.0]))
        g = je.default_gains_3d("feedback")
        kw = dict(mode="feedback")
        yield (je.simulate(tr, g, p, **kw), je.streaming_errors(tr, g, p, **kw))


def test_metrics_equal_a_numpy_reduction(x64, batch):
    r, streamed = batch
    stored = je.tracking_errors(r)
    assert isinstance(stored, je.TrackingErrors3D)
    for i in range(2):
        m = np.asarray(r.valid[i])
        mi = np.asarray(r.valid_input[i])
        assert m.sum() == [501, 301][i] and mi.sum() == m.sum() - 1
        err = {c: np.asarray(getattr(r, f"{c}_h")[i] - getattr(r, f"{c}_s")[i])[m]
               for c in COORDS}
        hor = np.hypot(err["x"], err["y"])
        sticks = np.stack([np.asarray(getattr(r, k)[i]) for k in
                           ("delta_coll", "delta_roll", "delta_pitch", "delta_yaw")])
        prev = np.concatenate([sticks[:, :1], sticks[:, :-1]], 1)
        rate = (((sticks - prev) / 0.01) ** 2).sum(0)[mi].mean()
        thr = np.min(np.stack([np.asarray(getattr(r, f)[i]) for f in ("f1", "f2", "f3", "f4")]),
                     0)[mi].min()
        expect = {f"max_e{c}": np.abs(e).max() for c, e in err.items()}
        expect.update({f"rms_e{c}": np.sqrt((e**2).mean()) for c, e in err.items()})
        expect.update(max_ehor=hor.max(), mse_stick_rate=rate, min_thrust=thr,
                      max_guidance=np.abs(np.asarray(r.z_s[i] - r.z_d[i])[m]).max(),
                      max_pitch_h=np.abs(np.asarray(r.theta_h[i])[m]).max())
        for k, v in expect.items():
            assert float(getattr(stored, k)[i]) == pytest.approx(v, rel=1e-10, abs=1e-14), k
            assert float(getattr(streamed, k)[i]) == pytest.approx(v, rel=1e-10, abs=1e-14), k
        assert float(stored.final_spacecraft.z[i]) == float(r.z_s[i][m][-1])
        assert float(expect["max_etheta"]) > 1e-4 and float(expect["max_ex"]) > 1e-3


def test_failure_status_and_first_failing_step(x64, params):
    tr = je.landing_trajectory_3d(-40.0, 0.1, 0.2, 4.0)
    g = je.default_gains_3d("feedback")._replace(k_pitch=-30.0, kd_pitch=0.0, ki_pitch=0.0)
    r = je.simulate(tr, g, params, mode="feedback", saturate=False)
    tilt = np.maximum.reduce([np.abs(np.asarray(a)) for a in (r.theta_h, r.phi_h, r.theta_s,
                                                              r.phi_s)])
    bad = ~np.isfinite(tilt) | (tilt > np.pi / 2)
    assert bad.any()
    first = int(np.argmax(bad))
    assert int(r.status) == int(je.Status.ROLL_BOUND) and int(r.first_failure) == first
    m = je.streaming_errors(tr, g, params, mode="feedback", saturate=False)
    assert int(m.status) == int(r.status) and int(m.first_failure) == first and bool(m.diverged)
