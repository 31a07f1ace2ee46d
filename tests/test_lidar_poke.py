"""The poke test of the LiDAR tracker (:meth:`BoxTracker._poking`): a small track coming at the
robot clearly fast is confirmed and dynamic at once, and a stick's tip that turns into a pole
keeps the speed its fit measured; on generated detections (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.config import load_config
from test_lidar_ballistic import FLOOR_M, detection, person_points
from test_lidar_perception import box_tracker

ROBOT_XY = np.zeros(2)
RATE_HZ = 20.0  # the shipped LiDAR rate
FRAME_S = 1.0 / RATE_HZ


@pytest.fixture(scope="module")
def cfg20():
    return load_config(sets=[f"lidar.rate_hz={RATE_HZ}"])


def stick_points(tip_xy, u, t0: float, rng, n: int, height: float = 0.35, length: float = 1.2):
    """``n`` points on a horizontal shaft whose tip is at ``tip_xy`` (m), lying along −u from it."""
    t = np.sort(rng.uniform(t0, t0 + FRAME_S, n))
    s = rng.uniform(0.0, length, n)
    s[0] = rng.uniform(0.0, 0.05)
    xy = np.asarray(tip_xy)[None, :] - s[:, None] * np.asarray(u)[None, :]
    return np.column_stack([xy, np.full(n, height)]) + rng.normal(0, 0.015, (n, 3)), t


def _tip(xy, t0: float, rng, n: int = 3, height: float = 0.35):
    """A thin shaft seen end-on: ``n`` points around its tip at ``xy`` (m), 0.35 m up."""
    t = np.sort(rng.uniform(t0, t0 + FRAME_S, n))
    p = np.column_stack([np.tile(np.asarray(xy, float), (n, 1)), np.full(n, height)]) + rng.normal(0, 0.015, (n, 3))
    return p, t


def _run(cfg20, velocity_m_s, start_xy=(1.6, 0.4), frames: int = 6, seed: int = 0,
         person_xy=None) -> list[bool]:
    """Per frame: whether the tip, moving at ``velocity_m_s`` (2,) from ``start_xy``, is reported
    (with ``person_xy``: a person stands there, seen for three frames before the tip appears)."""
    rng = np.random.default_rng(seed)
    tracker = box_tracker(cfg20)
    person = [] if person_xy is None else [lambda t0: person_points(person_xy, t0, rng)]
    for k in range(3 if person else 0):  # the person first: a person-sized track
        tracker.step(detection([f((k - 3) * FRAME_S) for f in person]), floor_z_m=FLOOR_M, robot_xy_m=ROBOT_XY)
    reported = []
    for k in range(frames):
        t0 = k * FRAME_S
        xy = np.asarray(start_xy) + np.asarray(velocity_m_s) * (t0 + 0.5 * FRAME_S)
        parts = [_tip(xy, t0, rng)] + [f(t0) for f in person]
        tracker.step(detection(parts, radius=[0.05] + [0.28] * len(person)), floor_z_m=FLOOR_M, robot_xy_m=ROBOT_XY)
        tip = [i for i, r in zip(tracker.ids, tracker.r) if r < 0.15]
        reported.append(bool(set(tip) & set(tracker.tracks(t0 + FRAME_S).ids.tolist())))
    return reported


@pytest.mark.parametrize("seed", range(4))
def test_a_tip_coming_at_the_robot_is_reported_after_three_detections(cfg20, seed):
    toward = -2.5 * np.array([1.6, 0.4]) / np.hypot(1.6, 0.4)  # 2.5 m/s at the robot
    got = _run(cfg20, toward, seed=seed)
    k = got.index(True)
    assert k + 1 <= cfg20.lidar_tracking.poke_min_detections + 1, got  # three detections (four on a noisy start)
    without = _run(cfg20.with_sets(["lidar_tracking.poke_range_m=0.0"]), toward, seed=seed)
    assert not any(without[: k + 1]), without  # confirmation and the motion test alone take longer


@pytest.mark.parametrize("velocity", [(2.5, 0.6), (0.6, -2.5), (-0.5, -0.1)])
def test_a_tip_going_away_past_or_slowly_is_no_poke(cfg20, velocity):
    # away from the robot, across its line of sight, or at 0.5 m/s: the usual confirmation rules
    assert not any(_run(cfg20, velocity, frames=cfg20.lidar_tracking.poke_min_detections + 1))


def test_a_poke_that_turns_into_a_pole_keeps_its_speed(cfg20):
    # the tip seen end-on for four frames, then the shaft behind it as an elongated cluster:
    # the new pole has too few ends to measure a speed, so the fit's carries on instead of 0
    rng = np.random.default_rng(3)
    u = -np.array([1.6, 0.4]) / np.hypot(1.6, 0.4)
    speed = 2.5
    tracker = box_tracker(cfg20)
    for k in range(6):
        t0 = k * FRAME_S
        xy = np.array([1.6, 0.4]) + speed * u * (t0 + 0.5 * FRAME_S)
        if k < 4:
            det = detection([_tip(xy, t0, rng)], radius=0.05)
        else:
            pts, t = stick_points(xy, u, t0, rng, 8)
            det = detection([(pts, t)], radius=0.05, elongated=[True], axis=[u])
        tracker.step(det, floor_z_m=FLOOR_M, robot_xy_m=ROBOT_XY)
    assert tracker.pole_on[0]
    v = tracker.tracks(6 * FRAME_S).v[0]
    assert float(v[:2] @ u) == pytest.approx(speed, abs=0.8)


def test_a_tip_born_beside_a_person_is_no_poke(cfg20):
    # a held stick's shaft fragments beside its holder seem to run along it: a track born within
    # fast_parent_gate_m of a person-sized one goes the usual way
    toward = -2.5 * np.array([1.6, 0.4]) / np.hypot(1.6, 0.4)
    alone = _run(cfg20, toward)
    beside = _run(cfg20, toward, person_xy=(2.4, 0.6))
    k = alone.index(True)
    assert not any(beside[: k + 1]), beside
