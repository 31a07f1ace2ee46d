"""The LiDAR tracker's batched Kalman filter against ``filterpy.kalman.KalmanFilter``.

:class:`~aprebot.perception.lidar.tracker.BoxTracker` keeps, per track, three independent (p, v)
filters (x, y, z constant velocity) and a fourth for the ballistic height (constant velocity plus
gravity), each with its covariance as three numbers. That split is exact for a position-only
measurement with diagonal noise; here a textbook 6-state constant-velocity filter and a 2-state
ballistic one (filterpy, same F, H, Q, R, P0) run on the same measurements at uneven intervals,
and the tracker must give the same states and covariances to float precision. filterpy is in the
``[eval]`` extra: the runtime never imports it, only this test does.
"""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.core.physics import GRAVITY_M_S2 as G_M_S2
from aprebot.perception.lidar.frontend import Clusters
from test_lidar_perception import box_tracker

kalman = pytest.importorskip("filterpy.kalman")
common = pytest.importorskip("filterpy.common")



def detection(z: np.ndarray, t_s: float) -> Clusters:
    """One person-sized detection centred at ``z`` (3,) m, W, at time ``t_s`` (its centroid is its
    centre: the tracker's reported position is then its filter's)."""
    c = np.asarray(z, dtype=float)[None, :]
    half = np.array([[0.25, 0.25, 0.8]])
    return Clusters(c, np.array([0.25]), c - half, c + half, np.array([t_s]), np.array([80]))


def filterpy_cv(q: np.ndarray, r: np.ndarray, z0: np.ndarray, vel_sigma: float):
    """6-state [x, vx, y, vy, z, vz] constant-velocity filter, white-noise acceleration of spectral
    densities ``q`` (3,) (m²/s³) per axis, position noise variances ``r`` (3,) m²; started at ``z0``
    at rest with position variance ``r`` and velocity variance ``vel_sigma``²."""
    kf = kalman.KalmanFilter(dim_x=6, dim_z=3)
    kf.x = np.array([z0[0], 0.0, z0[1], 0.0, z0[2], 0.0])
    kf.P = np.diag([r[0], vel_sigma ** 2, r[1], vel_sigma ** 2, r[2], vel_sigma ** 2])
    kf.H = np.zeros((3, 6))
    kf.H[[0, 1, 2], [0, 2, 4]] = 1.0
    kf.R = np.diag(r)
    return kf


def cv_matrices(dt: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    F = np.eye(6)
    Q = np.zeros((6, 6))
    for a in range(3):
        F[2 * a, 2 * a + 1] = dt
        Q[2 * a:2 * a + 2, 2 * a:2 * a + 2] = common.Q_continuous_white_noise(dim=2, dt=dt, spectral_density=q[a])
    return F, Q


def measurements(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) s, uneven (a 20 Hz LiDAR whose clusters' mean point times wander), and noisy
    centres (n, 3) m of a person walking and slowing down, on the ground."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.035, 0.065, n - 1)])
    p = np.column_stack([-2.0 + 1.2 * t - 0.1 * t ** 2, 3.0 - 0.5 * t, 0.9 + 0.02 * np.sin(3 * t)])
    return t, p + rng.normal(0.0, [0.05, 0.05, 0.08], (n, 3))


@pytest.fixture(scope="module")
def params(cfg):
    # no manoeuvre reopening: that is the tracker's own addition to the textbook filter
    return cfg.with_sets(["lidar_tracking.maneuver_nis=1.0e+12"])


def lockstep_cv(tracker_cfg, filter_cfg, t, z):
    """Run a tracker with the settings of ``tracker_cfg`` and filterpy's constant-velocity filter
    with ``filter_cfg``'s noises on the same measurements; yield (k, tracker, kf) after each update."""
    tracker = box_tracker(tracker_cfg)
    fp = filter_cfg.lidar_tracking
    q = np.array([fp.accel_noise_xy_m_s2, fp.accel_noise_xy_m_s2, fp.accel_noise_z_m_s2]) ** 2
    r = np.array([fp.meas_noise_xy_m, fp.meas_noise_xy_m, fp.meas_noise_z_m]) ** 2
    kf = filterpy_cv(q, r, z[0], fp.init_vel_sigma_m_s)
    tracker.step(detection(z[0], t[0]))
    for k in range(1, len(t)):
        F, Q = cv_matrices(t[k] - t[k - 1], q)
        kf.predict(F=F, Q=Q)
        kf.update(z[k])
        tracker.step(detection(z[k], t[k]))
        yield k, tracker, kf


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_constant_velocity_filter_matches_filterpy(params, seed):
    t, z = measurements(40, seed)
    for k, tracker, kf in lockstep_cv(params, params, t, z):
        assert len(tracker) == 1 and not tracker.grounded[0]
        assert tracker.X[0, :3] == pytest.approx(kf.x[[0, 2, 4]], abs=1e-9, rel=1e-9), k
        assert tracker.V[0, :3] == pytest.approx(kf.x[[1, 3, 5]], abs=1e-9, rel=1e-9), k
        for a in range(3):  # the covariance: var p, cov p v, var v per axis, and no cross-axis terms
            block = kf.P[2 * a:2 * a + 2, 2 * a:2 * a + 2]
            assert tracker.P[0, a] == pytest.approx([block[0, 0], block[0, 1], block[1, 1]], rel=1e-9, abs=1e-12)
        off = kf.P.copy()
        for a in range(3):
            off[2 * a:2 * a + 2, 2 * a:2 * a + 2] = 0.0
        assert np.abs(off).max() < 1e-12
    # the reported track is that filter's state (its centroid is its centre: no offset)
    assert tracker.x_p[0] == pytest.approx(kf.x[[0, 2, 4]], abs=1e-9)
    assert tracker.x_v[0] == pytest.approx(kf.x[[1, 3, 5]], abs=1e-9)


def test_the_ballistic_height_filter_matches_filterpy_with_gravity_as_a_control_input(params):
    """A ball in flight (no floor given: no bounce), heights measured with noise: the tracker's
    fourth axis is filterpy's 2-state filter with u = −g through B = [dt²/2, dt]."""
    rng = np.random.default_rng(5)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.04, 0.06, 14)])
    true = np.column_stack([-5.0 + 6.0 * t, 1.0 + 0.5 * t, 1.5 + 3.0 * t - 0.5 * G_M_S2 * t ** 2])
    z = true + rng.normal(0.0, [0.05, 0.05, 0.08], true.shape)
    tracker = box_tracker(params)
    lt = params.lidar_tracking
    qb, rz = lt.accel_noise_ballistic_m_s2 ** 2, lt.meas_noise_z_m ** 2
    kf = kalman.KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.x = np.array([z[0, 2], 0.0])
    kf.P = np.diag([rz, lt.init_vel_sigma_m_s ** 2])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[rz]])
    tracker.step(detection(z[0], t[0]))
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        kf.predict(u=np.array([-G_M_S2]), B=np.array([[0.5 * dt * dt], [dt]]), F=np.array([[1.0, dt], [0.0, 1.0]]),
                   Q=common.Q_continuous_white_noise(dim=2, dt=dt, spectral_density=qb))
        kf.update(np.array([z[k, 2]]))
        tracker.step(detection(z[k], t[k]))
        assert len(tracker) == 1
        assert tracker.X[0, 3] == pytest.approx(kf.x[0], abs=1e-9) and tracker.V[0, 3] == pytest.approx(kf.x[1], abs=1e-9)
        assert tracker.P[0, 3] == pytest.approx([kf.P[0, 0], kf.P[0, 1], kf.P[1, 1]], rel=1e-9, abs=1e-12)
    # and it has learnt the throw: the vertical velocity now is about 3 − g t (it starts at rest)
    assert tracker.V[0, 3] == pytest.approx(3.0 - G_M_S2 * t[-1], abs=1.0)


def test_the_comparison_would_catch_a_wrong_process_noise(params):
    """The same run with the tracker's process noise doubled parts from filterpy's: the check above
    compares something that can differ."""
    t, z = measurements(20, 0)
    noisy = params.with_sets([f"lidar_tracking.accel_noise_xy_m_s2={2 * params.lidar_tracking.accel_noise_xy_m_s2!r}"])
    for k, tracker, kf in lockstep_cv(noisy, params, t, z):
        pass
    assert abs(tracker.P[0, 0, 2] - kf.P[1, 1]) > 0.05 * kf.P[1, 1]
    assert np.abs(tracker.V[0, :2] - kf.x[[1, 3]]).max() > 1e-4
