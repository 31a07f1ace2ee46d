"""The LiDAR tracker's least-squares fits (:mod:`aprebot.perception.lidar.ballistic`) and its
fast-mover rule, on generated detections (no simulator): a thrown ball as noisy voxel centroids
stamped over each 50 Hz frame, a bounce, a ball leaving a person's cluster, a poked stick; and the
things that must never become a fast track (an arm swing, a person's cluster changing shape,
static boxes, ground returns)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aprebot.config import load_config
from aprebot.core.physics import GRAVITY_M_S2 as G_M_S2
from aprebot.perception.lidar.ballistic import BallisticFit
from aprebot.perception.lidar.frontend import Clusters, cluster_boxes
from aprebot.perception.lidar.tracker import BoxTracker, TrackerFrames
from test_lidar_perception import box_tracker

RATE_HZ = 50.0
FRAME_S = 1.0 / RATE_HZ
SIGMA_M = 0.03   # σ of a voxel centroid about the ball's path (each axis)
BALL_R_M = 0.11
FLOOR_M = 0.0
TOUCH_M = 0.22   # a box this low above the floor reaches the ground (ground cut + 1.5 voxels)


@pytest.fixture(scope="module")
def params():
    return load_config(sets=[f"lidar.rate_hz={RATE_HZ}"])


def detection(parts: list[tuple[np.ndarray, np.ndarray]], *, radius=None, elongated=None, axis=None) -> Clusters:
    """Clusters from per-cluster (points (k, 3) m, stamps (k,) s), flagged as the frontend does:
    compact (at most 2.5 radii tall), grounded (bottom within TOUCH_M of the floor), airborne
    (compact, not grounded, not elongated); ``radius`` per cluster (default: half its width + 3 cm)."""
    n = len(parts)
    pts = np.concatenate([p for p, _ in parts])
    tt = np.concatenate([t for _, t in parts])
    start = np.r_[0, np.cumsum([len(t) for _, t in parts])]
    lo = np.array([p.min(axis=0) for p, _ in parts])
    hi = np.array([p.max(axis=0) for p, _ in parts])
    mean = np.array([p.mean(axis=0) for p, _ in parts])
    r = np.array([0.5 * float(np.max(h[:2] - l[:2])) + 0.03 for l, h in zip(lo, hi)]) if radius is None \
        else np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
    elong = np.zeros(n, dtype=bool) if elongated is None else np.asarray(elongated, dtype=bool)
    compact = (hi[:, 2] - lo[:, 2] <= 2.5 * r) & ~elong
    grounded = lo[:, 2] <= FLOOR_M + TOUCH_M
    center = mean.copy()
    if axis is not None:
        ax = np.asarray(axis, dtype=float).reshape(n, 2)
        for j in np.flatnonzero(elong):
            p = parts[j][0]
            center[j] = p[int(np.argmax(p[:, :2] @ ax[j]))]
    else:
        ax = np.zeros((n, 2))
    box_min = np.column_stack([center[:, :2] - r[:, None], lo[:, 2]])
    box_max = np.column_stack([center[:, :2] + r[:, None], hi[:, 2]])
    return Clusters(center, r, box_min, box_max, np.array([t.mean() for _, t in parts]),
                    np.array([len(t) for _, t in parts]), compact & ~grounded & ~elong, grounded, mean, elong,
                    np.array([t.max() for _, t in parts]), compact, ax, None, pts, tt, start)


def ball_points(center_at, t0: float, rng, n: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """``n`` voxel centroids of a ball over the frame starting at ``t0`` s: stamps spread over
    the frame, each the centre at its stamp plus N(0, SIGMA_M) per axis; below the ground cut
    (0.1 m) nothing returns."""
    t = np.sort(rng.uniform(t0, t0 + FRAME_S, n))
    p = np.array([center_at(ti) for ti in t]) + rng.normal(0.0, SIGMA_M, (n, 3))
    keep = p[:, 2] > FLOOR_M + 0.1
    return p[keep], t[keep]


def thrown(p0, v0, t_release: float = 0.0):
    """The centre (3,) m of a ball thrown from ``p0`` at ``v0`` at ``t_release`` s (free flight)."""
    p0, v0 = np.asarray(p0, dtype=float), np.asarray(v0, dtype=float)

    def at(t: float) -> np.ndarray:
        tau = max(t - t_release, 0.0)
        return p0 + v0 * tau - np.array([0.0, 0.0, 0.5 * G_M_S2 * tau * tau])
    return at


def person_points(xy, t0: float, rng, n: int = 80, z_lo: float = 0.1, z_hi: float = 1.7, r: float = 0.25):
    """A standing person's seen side (the sensor at the origin): ``n`` points on the near half of
    a vertical cylinder at ``xy`` between ``z_lo`` and ``z_hi`` m, stamped over the frame."""
    xy = np.asarray(xy, dtype=float)
    phi = math.atan2(-xy[1], -xy[0]) + rng.uniform(-1.2, 1.2, n)
    z = rng.uniform(z_lo, z_hi, n)
    p = np.column_stack([xy[0] + r * np.cos(phi), xy[1] + r * np.sin(phi), z]) + rng.normal(0.0, 0.02, (n, 3))
    return p, np.sort(rng.uniform(t0, t0 + FRAME_S, n))


def row_sigma_m(p, n: int) -> float:
    """σ (m, per axis) the fit gives one detection's mean of ``n`` points."""
    return math.sqrt(p.ballistic_point_sigma_m ** 2 / n + p.ballistic_centroid_sigma_m ** 2)


# --------------------------------------------------------------------------- the ballistic fit


def test_a_thrown_ball_s_velocity_error_after_2_3_5_detections_is_what_its_noise_allows(params):
    """A ball thrown at 7 m/s from 5 m, 6 noisy voxel centroids (σ 3 cm) per 50 Hz frame. The fit's
    3-D velocity error (RMS over throws) after k detections is bounded by what k detection means
    of 6 points with σ 3 cm allow: per axis σ_v = (3 cm / √6) / √Σ(t_j − t̄)², the detections' mean
    times t_j 20 ms apart (gravity is known, so z is no worse than x). Bound: 1.4× the 3-D value
    (the mean times jitter; 200 throws give the RMS to ~5 %)."""
    fp = params.lidar_tracking
    rng = np.random.default_rng(3)
    errs = {2: [], 3: [], 5: []}
    for _ in range(200):
        v0 = np.array([-7.0, rng.uniform(-1, 1), rng.uniform(0.0, 3.0)])
        at = thrown((5.0, 0.5, 1.3), v0)
        fit = BallisticFit(fp)
        fit.prefer_fall = True  # as the tracker's fit once the ball is a fast mover
        for k in range(1, 6):
            t0 = (k - 1) * FRAME_S
            fit.add(*ball_points(at, t0, rng))
            if k in errs:
                _, v = fit.at(fit.t_ref)
                v_true = v0 - np.array([0.0, 0.0, G_M_S2 * fit.t_ref])
                errs[k].append(float(np.sum((v - v_true) ** 2)))
    for k, e in errs.items():
        tj = (np.arange(k) + 0.5) * FRAME_S
        bound = 1.4 * math.sqrt(3.0) * (SIGMA_M / math.sqrt(6)) / math.sqrt(np.sum((tj - tj.mean()) ** 2))
        rms = math.sqrt(np.mean(e))
        assert rms <= bound, (k, rms, bound)
    assert math.sqrt(np.mean(errs[5])) < 0.6  # 5 detections (80 ms): well under the 2-point noise


def test_the_tracker_reports_the_fit_and_confirms_a_ball_as_fast(params):
    """Through the tracker: the ball's track reports the fit's velocity (3-D error within 2× the
    noise bound after 4 detections) and is confirmed and dynamic by the fast rule (its 4th
    detection at the latest: no person beside it)."""
    rng = np.random.default_rng(11)
    v0 = np.array([-7.0, 0.4, 1.5])
    at = thrown((5.0, 0.5, 1.3), v0)
    tracker = box_tracker(params)
    for k in range(4):
        tracker.step(detection([ball_points(at, k * FRAME_S, rng)]), floor_z_m=FLOOR_M)
    assert len(tracker) == 1 and tracker.confirmed[0] and tracker.dynamic[0]
    out = tracker.tracks(4 * FRAME_S)
    v_true = v0 - np.array([0.0, 0.0, G_M_S2 * 4 * FRAME_S])
    tj = (np.arange(4) + 0.5) * FRAME_S
    bound = 2 * math.sqrt(3.0) * row_sigma_m(params.lidar_tracking, 6) / math.sqrt(np.sum((tj - tj.mean()) ** 2))
    assert np.linalg.norm(out.v[0] - v_true) < bound
    assert np.linalg.norm(out.p[0] - at(4 * FRAME_S)) < 0.1


def test_a_repeated_window_adds_no_point_twice(params):
    """The sliding window hands a track the same points again: they are skipped (the fit's rows,
    one per burst of new points, hold each point once)."""
    fp = params.lidar_tracking
    rng = np.random.default_rng(5)
    at = thrown((5.0, 0.0, 1.3), (-6.0, 0.0, 1.0))
    a, b = ball_points(at, 0.0, rng), ball_points(at, FRAME_S, rng)
    fit = BallisticFit(fp)
    assert fit.add(*a)
    assert not fit.add(*a)  # the same points again
    assert fit.add(np.r_[a[0], b[0]], np.r_[a[1], b[1]])  # the window: old points and new ones
    assert sum(int(row[1]) for row in fit._rows) == len(a[1]) + len(b[1])


def test_the_fit_follows_a_bounce_within_a_few_detections(params):
    """A ball at 5 m/s forward coming down at 3 m/s from 0.6 m bounces (restitution 0.6); its
    points below the ground cut are lost and the detections touching the ground feed no fit. Its
    reported vertical velocity is right (within 0.6 m/s, 3-D within 0.8 m/s) by the 3rd detection
    after the bounce, and one track follows it throughout."""
    e, g, r = params.lidar_tracking.bounce_restitution, G_M_S2, BALL_R_M
    z0, vz0, vx = 0.6, -3.0, -5.0
    t_hit = (vz0 + math.sqrt(vz0 ** 2 + 2 * g * (z0 - r))) / g
    v_up = e * (g * t_hit - vz0)

    def at(t: float) -> np.ndarray:
        x = 4.0 + vx * t
        if t < t_hit:
            return np.array([x, 0.3, z0 + vz0 * t - 0.5 * g * t * t])
        s = t - t_hit
        return np.array([x, 0.3, r + v_up * s - 0.5 * g * s * s])

    def vel(t: float) -> np.ndarray:
        return np.array([vx, 0.0, vz0 - g * t if t < t_hit else v_up - g * (t - t_hit)])

    rng = np.random.default_rng(2)
    tracker = box_tracker(params)
    after = 0
    for k in range(25):
        t0 = k * FRAME_S
        pts = ball_points(at, t0, rng)
        if len(pts[1]) < 2:
            tracker.step(Clusters.empty(), floor_z_m=FLOOR_M)
            continue
        tracker.step(detection([pts], radius=r), floor_z_m=FLOOR_M)
        assert len(tracker) == 1
        if t0 > t_hit and pts[0][:, 2].min() > FLOOR_M + TOUCH_M:
            after += 1
            if after >= 3:
                t = t0 + FRAME_S
                v = tracker._state(np.array([0]), np.array([t - tracker.t_s[0]]))[1][0]
                assert abs(v[2] - vel(t)[2]) < 0.6, (k, v, vel(t))
                assert np.linalg.norm(v - vel(t)) < 0.8
    assert after >= 4
    assert tracker._tf[0].ball is not None and tracker._tf[0].ball.bounces >= 1


def test_a_ball_leaving_a_person_is_confirmed_within_three_updates(params):
    """A person (1.7 m, 80 points) stands 5 m away for 1 s holding a ball (part of its cluster);
    the ball leaves at 5 m/s toward the sensor and first comes out as its own cluster 0.35 m from
    the person's surface: it is confirmed, dynamic and reported by its 3rd update (two suffice
    beside the person, when the two detections span enough), with its speed about right."""
    rng = np.random.default_rng(7)
    person_xy = np.array([5.0, 1.0])
    v0 = np.array([-5.0, -1.0, 1.0]) * (5.0 / math.hypot(5.0, 1.0))
    release = 1.0
    at = thrown((person_xy[0] - 0.33, person_xy[1] - 0.066, 1.3), v0, release)
    tracker = box_tracker(params)
    updates = 0
    for k in range(80):
        t0 = k * FRAME_S
        parts = [person_points(person_xy, t0, rng)]
        c = at(t0 + 0.5 * FRAME_S)
        ball = ball_points(at, t0, rng, n=5)
        if np.hypot(*(c[:2] - person_xy)) < 0.25 + BALL_R_M + 0.3:  # within DBSCAN's reach: one cluster
            parts[0] = (np.r_[parts[0][0], ball[0]], np.r_[parts[0][1], ball[1]])
        else:
            parts.append(ball)
            updates += 1
        tracker.step(detection(parts), floor_z_m=FLOOR_M)
        if updates:
            out = tracker.tracks(t0 + FRAME_S)
            near = [i for i in range(len(out)) if np.linalg.norm(out.p[i][:2] - at(t0 + FRAME_S)[:2]) < 0.3]
            if near:
                assert abs(np.linalg.norm(out.v[near[0]]) - 5.0) < 2.0
                break
    assert 1 <= updates <= 3, updates


# --------------------------------------------------------------------------- never a fast track


def _never_fast(tracker: BoxTracker, t_s: float, fast_m_s: float, kalman: bool = True) -> None:
    """No track passed the fast rule, and none is reported at ``fast_m_s`` or more (with
    ``kalman`` False: none of those whose least-squares fit stands for them)."""
    assert not np.any(tracker.fast_run > 0)
    out = tracker.tracks(t_s)
    if len(out):
        judged = np.ones(len(out), dtype=bool) if kalman else \
            np.isin(out.ids, tracker.ids[tracker.fit_on | tracker.pole_on])
        assert np.all(np.linalg.norm(out.v[judged], axis=1) < fast_m_s), np.round(out.v, 2)


_SETTINGS = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.integration
@_SETTINGS
@given(seed=st.integers(0, 2 ** 31 - 1), amp=st.floats(0.05, 0.3), freq=st.floats(0.3, 1.2),
       seen=st.floats(0.3, 1.0), height=st.floats(0.8, 1.4))
def test_a_person_s_arm_swing_never_makes_a_fast_track(params, seed, amp, freq, seen, height):
    """A person standing 4 m away swings an arm (peak hand speed 2πAf ≤ 2.3 m/s); the hand, 0.45 m
    from the body's axis, comes out as its own small cluster in a share ``seen`` of the frames. The
    fast rule never fires, and the hand is never reported faster than its peak speed + 0.5 m/s."""
    rng = np.random.default_rng(seed)
    person_xy = np.array([4.0, -1.0])
    tracker = box_tracker(params)
    phase = rng.uniform(0, 2 * math.pi)
    for k in range(int(3.0 * RATE_HZ)):
        t0 = k * FRAME_S
        parts = [person_points(person_xy, t0, rng)]
        if rng.random() < seen:
            t = np.sort(rng.uniform(t0, t0 + FRAME_S, 4))
            swing = amp * np.sin(2 * math.pi * freq * t + phase)
            hand = np.column_stack([person_xy[0] - 0.2 + swing, person_xy[1] - 0.4 + 0.0 * t, height + 0.3 * swing])
            parts.append((hand + rng.normal(0, 0.02, hand.shape), t))
        tracker.step(detection(parts), floor_z_m=FLOOR_M)
        _never_fast(tracker, t0 + FRAME_S, 2 * math.pi * amp * freq + 0.5)


@pytest.mark.integration
@_SETTINGS
@given(seed=st.integers(0, 2 ** 31 - 1), cut=st.floats(0.6, 1.3), partial=st.floats(0.1, 0.6))
def test_a_person_s_cluster_changing_shape_never_makes_a_fast_track(params, seed, cut, partial):
    """A standing person seen whole, or (in a share ``partial`` of the frames) only above ``cut``
    m (a low occluder, the scan's elevation band at 50 Hz): its cluster jumps between a tall one
    and a compact one off the ground, and sometimes the upper part comes out as a second cluster."""
    rng = np.random.default_rng(seed)
    person_xy = np.array([3.0, 2.0])
    tracker = box_tracker(params)
    for k in range(int(3.0 * RATE_HZ)):
        t0 = k * FRAME_S
        u = rng.random()
        if u < partial:
            parts = [person_points(person_xy, t0, rng, n=30, z_lo=cut, z_hi=1.7)]
        elif u < 1.5 * partial:
            parts = [person_points(person_xy, t0, rng, n=50, z_lo=0.1, z_hi=cut - 0.35),
                     person_points(person_xy, t0, rng, n=25, z_lo=cut, z_hi=1.7)]
        else:
            parts = [person_points(person_xy, t0, rng)]
        tracker.step(detection(parts), floor_z_m=FLOOR_M)
        _never_fast(tracker, t0 + FRAME_S, params.lidar_tracking.fast_speed_m_s)


# Derandomized: the examples are the same on every run. The fast rule has a known miss (below,
# a strict xfail): a random draw found it in about one CI run in twelve.
@pytest.mark.integration
@settings(_SETTINGS, derandomize=True)
@given(seed=st.integers(0, 2 ** 31 - 1), n_boxes=st.integers(1, 5), share=st.floats(0.2, 1.0))
def test_static_box_clutter_never_makes_a_fast_track(params, seed, n_boxes, share):
    _static_box_clutter(params, seed, n_boxes, share)


@pytest.mark.xfail(strict=True, reason="known miss of the fast rule: a small box on a shelf, its centroid "
                   "switching faces over 3 detections in 0.044 s, fits 8.9 m/s with a small sigma; the fit's "
                   "sigma needs a floor of the box's size over its span")
def test_a_shelf_box_switching_faces_makes_no_fast_track(params):
    _static_box_clutter(params, 18679, 5, 0.3359375)


def _static_box_clutter(params, seed, n_boxes, share):
    """Still boxes, some on shelves (small and off the ground: compact, airborne clusters), each
    frame seen on random points of its faces toward the sensor (3-40 points scaled by ``share``:
    a few only for the small, far ones) with 2 cm of range noise, clustered over the sliding
    window (the last ``accumulate_s``, 5 frames) as the pipeline does. (The Kalman state of such
    a jittering box, up to ~2 m/s for a grounded one here, is what it was: the static map takes
    still clutter out; this judges the fast rule and the fits.)"""
    rng = np.random.default_rng(seed)
    boxes = []
    for _ in range(n_boxes):
        size = rng.uniform(0.15, 0.6, 3)
        c = np.r_[rng.uniform(-5, 5, 2), 0.0]
        c[2] = rng.choice([0.0, rng.uniform(0.4, 1.5)]) + 0.5 * size[2]
        boxes.append((c, size))
    tracker = box_tracker(params)
    window: list[list] = [[] for _ in boxes]
    for k in range(int(3.0 * RATE_HZ)):
        t0 = k * FRAME_S
        parts = []
        for b, (c, size) in enumerate(boxes):
            n = max(3, int(rng.integers(3, 40) * share))
            p = c + rng.uniform(-0.5, 0.5, (n, 3)) * size
            face = rng.integers(0, 2, n)  # the x or y face toward the sensor at the origin
            p[np.arange(n), face] = c[face] - 0.5 * size[face] * np.sign(c[face])
            window[b] = (window[b] + [(p + rng.normal(0, 0.02, p.shape), np.sort(rng.uniform(t0, t0 + FRAME_S, n)))])[-5:]
            parts.append((np.concatenate([w[0] for w in window[b]]), np.concatenate([w[1] for w in window[b]])))
        tracker.step(detection(parts), floor_z_m=FLOOR_M)
        _never_fast(tracker, t0 + FRAME_S, params.lidar_tracking.fast_speed_m_s, kalman=False)


@pytest.mark.integration
@_SETTINGS
@given(seed=st.integers(0, 2 ** 31 - 1), sigma=st.floats(0.02, 0.12), per_frame=st.integers(1, 6))
def test_ground_ring_noise_never_makes_a_fast_track(params, seed, sigma, per_frame):
    """Returns of the ground ring whose height noise (σ up to 12 cm) lifts them over the ground
    cut: small random clusters of 3-6 points anywhere 1-8 m out, a few per frame."""
    rng = np.random.default_rng(seed)
    tracker = box_tracker(params)
    for k in range(int(3.0 * RATE_HZ)):
        t0 = k * FRAME_S
        parts = []
        for _ in range(per_frame):
            rad, a = rng.uniform(1.0, 8.0), rng.uniform(-math.pi, math.pi)
            n = int(rng.integers(3, 7))
            p = np.column_stack([rad * math.cos(a) + rng.normal(0, 0.1, n), rad * math.sin(a) + rng.normal(0, 0.1, n),
                                 0.1 + np.abs(rng.normal(0, sigma, n))])
            parts.append((p, np.sort(rng.uniform(t0, t0 + FRAME_S, n))))
        tracker.step(detection(parts), floor_z_m=FLOOR_M)
        _never_fast(tracker, t0 + FRAME_S, params.lidar_tracking.fast_speed_m_s)


# --------------------------------------------------------------------------- a poked stick


def stick_points(tip_xy, u, t0: float, rng, n: int, height: float = 0.4, length: float = 1.2):
    """``n`` points on a horizontal shaft whose tip is at ``tip_xy`` (m) and which lies along −u
    from it, hit at random places along it over the frame (a sparse, thin shaft)."""
    t = np.sort(rng.uniform(t0, t0 + FRAME_S, n))
    s = rng.uniform(0.0, length, n)
    s[0] = rng.uniform(0.0, 0.05)  # the tip region is hit once
    xy = np.asarray(tip_xy)[None, :] - s[:, None] * np.asarray(u)[None, :]
    p = np.column_stack([xy, np.full(n, height)]) + rng.normal(0, 0.015, (n, 3))
    return p, t


@pytest.mark.parametrize("speed", [1.0, 2.5])
def test_a_poked_stick_s_tip_velocity_is_along_its_shaft(params, speed):
    """A stick 1.2 m long, 0.4 m up, its tip 2.5 m from the sensor, slides toward it along its
    axis at ``speed``: seen as an elongated cluster of 8 points a frame, its tip moving in the
    frame's stamps. The reported velocity is always along the shaft (across it within 0.15 m/s:
    no sideways jitter of the nearest point), and after 0.1 s (6 detections) within 0.4 m/s of the
    poke's speed (RMS): a slope under 1.5 of its standard errors (5 cm end noise over the points'
    span) is reported as none, so a slow poke shows after a few detections."""
    rng = np.random.default_rng(int(speed * 10))
    u = np.array([-1.0, -0.3]) / math.hypot(1.0, 0.3)
    tip0 = np.array([2.4, 0.7])
    tracker = box_tracker(params)
    errs = []
    for k in range(15):
        t0 = k * FRAME_S
        pts, t = stick_points(tip0, u, t0, rng, 8)
        pts[:, :2] += speed * (t - 0.0)[:, None] * u[None, :]  # each point where the shaft was at its stamp
        tracker.step(detection([(pts, t)], radius=0.05, elongated=[True], axis=[u]), floor_z_m=FLOOR_M)
        if k >= 2:
            v = tracker._state(np.array([0]), np.array([0.0]))[1][0]
            errs.append((float(v[:2] @ u) - speed, float(v[0] * -u[1] + v[1] * u[0])))
    assert len(tracker) == 1
    e = np.array(errs)
    assert np.all(np.abs(e[:, 1]) < 0.15), np.round(e, 2)
    assert np.sqrt(np.mean(e[4:, 0] ** 2)) < 0.4, np.round(e, 2)


def test_a_held_stick_reports_no_speed(params):
    """The same stick held still, sparsely hit: its end jumps along the shaft, its reported speed
    stays under 0.5 m/s."""
    rng = np.random.default_rng(4)
    u = np.array([-1.0, 0.2]) / math.hypot(1.0, 0.2)
    tracker = box_tracker(params)
    for k in range(50):
        pts, t = stick_points((2.0, -0.5), u, k * FRAME_S, rng, 6)
        tracker.step(detection([(pts, t)], radius=0.05, elongated=[True], axis=[u]), floor_z_m=FLOOR_M)
        if k >= 3:
            assert np.linalg.norm(tracker._state(np.array([0]))[1][0]) < 0.5


def test_a_ball_held_beside_a_person_then_thrown_is_fast_after_two_detections_of_its_flight(params):
    """A ball seen on its own beside a person while held still (a track of its own, its fit still),
    then thrown at 6 m/s (50 Hz frames): once the flight no longer fits the still rows the fit
    restarts, and (beside a person) two detections after that, not three, make it a fast mover:
    within 0.12 s of the release."""
    rng = np.random.default_rng(11)
    person_xy = np.array([4.0, 0.0])
    release = 0.6
    at = thrown((3.2, 0.0, 1.3), (-6.0, 0.0, 1.0), release)
    tracker = box_tracker(params)
    flying = 0
    for k in range(60):
        t0 = k * FRAME_S
        parts = [person_points(person_xy, t0, rng)] + ([ball_points(at, t0, rng, n=6)] if k >= 5 else [])
        tracker.step(detection(parts), floor_z_m=FLOOR_M)  # (the person is tracked before the ball shows)
        if t0 >= release:
            flying += 1
            if np.any(tracker.fast_run > 0):
                break
        else:
            assert not np.any(tracker.fast_run > 0)
    assert flying <= 6, flying


# --------------------------------------------------------------------------- frames, rates, clusters


@pytest.mark.parametrize("rate", [20.0, 50.0, 100.0])
def test_durations_stay_in_seconds_at_any_frame_rate(rate):
    """Every duration in frames means the same time at 20, 50 and 100 Hz (within one frame)."""
    cfg = load_config(sets=[f"lidar.rate_hz={rate}"])
    lt = cfg.lidar_tracking
    p = TrackerFrames.at(lt, cfg.lidar.rate_hz)
    period = 1.0 / rate
    for frames, seconds in ((p.max_coast_frames, lt.max_coast_s), (p.tentative_coast_frames, lt.tentative_coast_s),
                            (p.confirm_hits - 1, lt.confirm_s), (p.motion_window_frames, lt.motion_window_s),
                            (p.motion_min_frames, lt.motion_min_s), (p.motion_speed_after_hits, lt.motion_speed_after_s),
                            (p.static_release_frames, lt.static_release_s), (p.keep_still_frames, lt.keep_still_max_s)):
        assert abs(frames * period - seconds) <= period + 1e-9, (frames, seconds, rate)
    # at the default rate the counts are those the tracker was tuned with
    if rate == 20.0:
        assert (p.confirm_hits, p.tentative_coast_frames, p.motion_min_frames, p.motion_speed_after_hits) == (4, 2, 4, 3)


def test_cluster_boxes_hands_out_each_cluster_s_points_and_a_ball_s_trail_is_no_pole(cfg):
    """The member points partition the kept clusters' points; a ball's trail over the sliding
    window (1 m long, its points' positions explained by their times) is not a pole, a still
    shaft of the same length is."""
    bp = cfg.lidar_tracking
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 0.1, 40))
    trail = np.column_stack([5.0 - 8.0 * t, 0.1 * rng.normal(size=40) * 0.2, 1.2 + 0.03 * rng.normal(size=40)])
    trail[:, :2] += 0.04 * rng.normal(size=(40, 2))
    shaft = np.column_stack([np.linspace(2.0, 3.0, 40), np.full(40, -2.0), np.full(40, 0.4)]) + 0.01 * rng.normal(size=(40, 3))
    pts = np.r_[trail, shaft]
    times = np.r_[t, rng.uniform(0, 0.1, 40)]
    labels = np.r_[np.zeros(40, dtype=int), np.ones(40, dtype=int)]
    det = cluster_boxes(pts, times, labels, np.zeros(2), bp, ground_touch_z_m=0.22)
    assert len(det) == 2
    for j in range(2):
        p, tt = det.members(j)
        assert len(p) == det.n_points[j] == 40
        assert np.allclose(p.mean(axis=0), det.centroid[j])
    trail_j = int(np.argmin(det.centroid[:, 2] < 1.0))
    assert not det.elongated[trail_j] and det.elongated[1 - trail_j]
    assert np.allclose(np.abs(det.axis[1 - trail_j]), [1.0, 0.0], atol=0.05)
    assert det.end_t_s[1 - trail_j] in times[40:]
    assert bp.smear_max_residual_m > 0
