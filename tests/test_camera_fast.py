"""The camera's track models for fast objects and the per-axis fusion with the LiDAR, on generated
measurements (no simulator): the ballistic least-squares fit of a thrown ball through a bounce,
the constant-velocity fit of a stick's tip, the class dispatch, and the inverse-variance
combination in the line-of-sight frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.physics import GRAVITY_M_S2 as G_M_S2
from aprebot.perception.camera.state import BallisticFit, ConstantVelocityFit, TrackMotion, VelocityEstimator, line_fit
from aprebot.perception.fusion import camera_sigma, camera_state_covariance, fuse_per_axis, lidar_sigma, los_frame

R_BALL = 0.11  # m
RESTITUTION = 0.7
P0 = np.array([6.0, 1.5, 1.0])  # m, W
V0 = 7.0 * np.array([-0.8, -0.2, 0.45]) / np.linalg.norm([-0.8, -0.2, 0.45])  # a 7 m/s throw


def throw(t: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre (m) and velocity (m/s) in W at ``t`` s of the ball thrown from P0 at V0, bouncing on
    the floor (z = 0) with vertical restitution RESTITUTION, its horizontal velocity kept."""
    p, v, t0 = P0.copy(), V0.copy(), 0.0
    while True:
        z0, vz = p[2] - R_BALL, v[2]
        hit = (vz + math.sqrt(vz * vz + 2 * G_M_S2 * z0)) / G_M_S2
        if t0 + hit >= t:
            d = t - t0
            return p + v * d - [0, 0, 0.5 * G_M_S2 * d * d], v - [0, 0, G_M_S2 * d]
        p = p + v * hit - [0, 0, 0.5 * G_M_S2 * hit * hit]
        v = v - [0, 0, G_M_S2 * hit]
        v[2] = -RESTITUTION * v[2]
        t0 += hit


BOUNCE_S = (V0[2] + math.sqrt(V0[2] ** 2 + 2 * G_M_S2 * (P0[2] - R_BALL))) / G_M_S2  # first contact (s)


def run_throw(rate_hz: float, sigma_m: float, rng, t_end: float = 1.5):
    """Feed a BallisticFit (and the person's estimator, for comparison) with noisy measurements of
    the throw; per measurement: (flight 0 or 1, measurements since its start, velocity error of
    the fit, of the smoothed differencing) m/s."""
    fit, old = BallisticFit(0.5, 0.4), VelocityEstimator(0.3)
    out, flight, n = [], 0, 0
    t = rng.uniform(0.0, 1.0 / rate_hz)
    while t < t_end:
        p, v = throw(t)
        m = p + rng.normal(0.0, sigma_m, 3)
        airborne = bool(m[2] - R_BALL > 0.05)  # measure()'s test: 5 cm clear of the floor
        event = fit.add(t, m, airborne, R_BALL, 0.0)
        old.add(t, m, airborne)
        if event in ("bounce", "landed") or (event == "launch" and flight == 0 and n > 0):
            flight, n = flight + 1, 0
        n += 1
        if flight <= 1:
            out.append((flight, n, float(np.linalg.norm(fit.fit().v - v)), float(np.linalg.norm(old.velocity() - v))))
        t += 1.0 / rate_hz
    return out


def test_the_throw_bounces_once_in_view():
    assert 0.8 < BOUNCE_S < 1.0
    _, v = throw(BOUNCE_S + 1e-6)
    assert v[2] > 3.0  # the second arc lasts 2·v_z/g > 0.6 s


@pytest.mark.parametrize("rate_hz", [15.0, 30.0])
def test_noise_free_fit_is_exact_from_the_second_measurement_and_after_the_bounce(rate_hz):
    rng = np.random.default_rng(0)
    rows = run_throw(rate_hz, 0.0, rng)
    first = [e for f, n, e, _ in rows if f == 0 and n >= 2]
    assert max(first) < 1e-9  # gravity known: two points fix the arc
    # after the contact the fit restarts from the contact point on the old arc: exact again
    after = [e for f, n, e, _ in rows if f == 1 and n >= 2]
    assert len(after) >= 5 and max(after) < 1e-6


@pytest.mark.integration
def test_velocity_error_of_a_7_m_s_throw_after_2_3_5_measurements_through_a_bounce():
    """σ 3 cm per axis at 30 Hz: the RMS velocity error (3-D) after 2, 3 and 5 measurements of
    each flight, with its theory for the first (σ·√3/√Σ(t − t̄)²: 2.2, 1.1, 0.49 m/s)."""
    rng = np.random.default_rng(1)
    rows = [r for _ in range(200) for r in run_throw(30.0, 0.03, rng)]

    def rms(flight, n, col=2):
        e = np.array([r[col] for r in rows if r[0] == flight and r[1] == n])
        assert len(e) >= 150
        return float(np.sqrt(np.mean(e ** 2)))

    dt = 1 / 30
    for n, bound in ((2, 2.5), (3, 1.3), (5, 0.6)):
        tc = (np.arange(n) - (n - 1) / 2) * dt
        theory = 0.03 * math.sqrt(3) / math.sqrt(float(tc @ tc))
        assert rms(0, n) < bound and rms(0, n) == pytest.approx(theory, rel=0.2)
    # through the bounce: the new arc starts at the contact point (or the last point on the floor)
    after = [rms(1, n) for n in (2, 3, 5)]
    assert after[0] < 2.0 and after[1] < 1.2 and after[2] < 0.8
    assert after[0] > after[1] > after[2]
    # smoothed differencing across the bounce is off by metres per second
    assert rms(1, 3, col=3) > 3.0 and after[1] < 0.3 * rms(1, 3, col=3)


def test_a_measurement_far_off_the_arc_restarts_the_fit():
    fit = BallisticFit(0.5, 0.4)
    for k in range(5):
        p, _ = throw(k / 30)
        assert fit.add(k / 30, p, True, R_BALL, 0.0) in ("", "launch")
    p, _ = throw(5 / 30)
    assert fit.add(5 / 30, p + [0.0, 1.0, 0.0], True, R_BALL, 0.0) == "restart"  # caught, deflected, another ball
    f = fit.fit()
    assert math.isinf(f.c_vv) and len(fit) == 1  # velocity unknown until the next measurement
    assert fit.events["restarts"] == 1


def test_a_ball_on_the_floor_rolls_at_constant_velocity():
    fit = BallisticFit(0.5, 0.4, ground_window_s=0.2)
    v = np.array([2.0, -1.0, 0.0])
    for k in range(8):
        t = k / 30
        fit.add(t, np.array([1.0, 0.0, R_BALL]) + v * t, False, R_BALL, 0.0)
    f = fit.fit()
    assert not f.ballistic and np.allclose(f.v, v)
    p, _, _, _ = f.at(f.t_s + 0.1)
    assert np.allclose(p, np.array([1.0, 0.0, R_BALL]) + v * (f.t_s + 0.1))  # no gravity on the floor


@pytest.mark.parametrize("rate_hz", [15.0, 30.0])
def test_stick_tip_constant_velocity_fit_over_a_window_in_seconds(rate_hz):
    rng = np.random.default_rng(2)
    v = np.array([-2.5, 0.4, 0.0])  # a poke
    errs = []
    for _ in range(200):
        fit = ConstantVelocityFit(0.2)
        for k in range(12):
            t = k / rate_hz
            fit.add(t, np.array([2.0, 0.0, 0.4]) + v * t + rng.normal(0, 0.02, 3))
        f = fit.fit()
        assert f.t_s - fit.window.t[0] <= 0.2 + 1e-9 + 1 / rate_hz  # the window holds 0.2 s
        errs.append(f.v - v)
    errs = np.array(errs)
    # the empirical spread matches the fit's own factor: cov(v) = c_vv·σ²
    assert np.std(errs[:, 0]) == pytest.approx(math.sqrt(f.c_vv) * 0.02, rel=0.2)
    assert np.sqrt(np.mean(np.sum(errs ** 2, axis=1))) < (0.45 if rate_hz == 30 else 0.6)


def test_line_fit_covariance_factors():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    a, b, c_aa, c_ab, c_bb = line_fit(t, np.c_[1.0 + 2.0 * t])
    assert a[0] == pytest.approx(1.6) and b[0] == pytest.approx(2.0)
    A = np.c_[np.ones(4), t - t[-1]]
    inv = np.linalg.inv(A.T @ A)
    assert (c_aa, c_ab, c_bb) == pytest.approx((inv[0, 0], inv[0, 1], inv[1, 1]))
    one = line_fit(t[:1], np.c_[[3.0]])
    assert one[1][0] == 0.0 and math.isinf(one[4])


def test_track_motion_uses_the_model_of_the_class():
    cs = load_config(sets=["camera_state.velocity_window_s=0.3", "camera_state.ballistic_window_s=0.5",
                           "camera_state.stick_window_s=0.2"]).camera_state
    m = TrackMotion(cs)
    for k in range(6):
        t = k / 30
        p, _ = throw(t)
        m.add(t, p, True, R_BALL, 0.0)
    _, v_true = throw(5 / 30)
    ball = m.fit("ball")
    assert ball.ballistic and np.allclose(ball.v, v_true, atol=1e-9)
    stick = m.fit("stick")
    assert not stick.ballistic and abs(stick.v[2] - v_true[2]) > 0.5  # a straight line through an arc
    person = m.fit("human")
    assert person.v[2] == 0.0 and not person.ballistic
    p1, v1, _, _ = ball.at(ball.t_s + 0.1)
    p_true, v_true = throw(ball.t_s + 0.1)
    assert np.allclose(p1, p_true, atol=1e-9) and np.allclose(v1, v_true, atol=1e-9)


# -- per-axis fusion ---------------------------------------------------------------------------------


def test_los_frame_axes():
    R = los_frame(np.array([3.0, 4.0, 0.0]))
    assert np.allclose(R.T @ R, np.eye(3))
    assert np.allclose(R[:, 0], [0.6, 0.8, 0.0]) and R[2, 1] == pytest.approx(0.0)  # lateral is horizontal
    assert R[2, 2] > 0.99  # vertical points up


def test_per_axis_fusion_beats_each_sensor_on_its_weak_axis():
    """A ball 5 m away, 30° off the camera's axis and 0.5 m up: the camera σ along its ray
    0.11 m, across 0.02 m; the LiDAR 0.03 m in range, 0.065 m across. Fused, the range error is
    smaller than the camera's and the lateral error smaller than the LiDAR's."""
    rng = np.random.default_rng(3)
    fs = load_config().fusion
    origin = np.array([0.0, 0.0, 0.35])
    truth = origin + 5.0 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30)), 0.1])
    R = los_frame(truth - origin)
    d = float(np.linalg.norm(truth - origin))
    s_cam, s_lid = camera_sigma(fs, d), lidar_sigma(fs, d)
    assert s_cam[0] > 3 * s_lid[0] and s_cam[1] < 0.5 * s_lid[1]
    err = {"camera": [], "lidar": [], "fused": []}
    for _ in range(4000):
        cam = truth + R @ (s_cam * rng.standard_normal(3))
        lid = truth + R @ (s_lid * rng.standard_normal(3))
        fused, var = fuse_per_axis(cam, s_cam ** 2, lid, s_lid ** 2, R)
        for k, x in (("camera", cam), ("lidar", lid), ("fused", fused)):
            err[k].append(R.T @ (x - truth))
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in err.items()}
    assert rms["fused"][0] < 0.5 * rms["camera"][0]  # range: the LiDAR's
    assert rms["fused"][1] < 0.5 * rms["lidar"][1]  # lateral: the camera's
    assert np.all(rms["fused"] <= np.minimum(rms["camera"], rms["lidar"]) * 1.05)
    assert np.allclose(np.sqrt(var), rms["fused"], rtol=0.1)  # and it knows its own spread


def test_fusion_with_an_unknown_axis_keeps_the_other_sensor():
    R = np.eye(3)
    x, var = fuse_per_axis(np.array([1.0, 2.0, 3.0]), np.array([0.01, 0.01, np.inf]),
                           np.array([1.1, 2.1, 3.5]), np.array([0.01, 0.01, 0.04]), R)
    assert np.allclose(x, [1.05, 2.05, 3.5]) and var[2] == pytest.approx(0.04)


def test_camera_state_covariance_grows_with_extrapolation():
    from aprebot.perception.camera.state import MotionFit

    sigma = np.array([0.1, 0.01, 0.01])
    fit = MotionFit(1.0, np.zeros(3), np.zeros(3), True, 0.4, 1.0, 5.0)
    var_p0, var_v = camera_state_covariance(fit, 1.0, sigma, 5.0)
    var_p1, _ = camera_state_covariance(fit, 1.1, sigma, 5.0)
    assert np.allclose(var_p0, 0.4 * sigma ** 2) and np.allclose(var_v, 5.0 * sigma ** 2)
    assert np.all(var_p1 > var_p0)
    unknown = MotionFit(1.0, np.zeros(3), np.zeros(3))
    var_p, var_v = camera_state_covariance(unknown, 1.05, sigma, 5.0)
    assert np.allclose(var_v, 25.0) and np.allclose(var_p, sigma ** 2 + 25.0 * 0.05 ** 2)
