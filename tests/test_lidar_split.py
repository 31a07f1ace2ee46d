"""Cutting a person's cluster at the hand (:mod:`aprebot.perception.lidar.split`): on generated
points, the moving points a person just threw are split off and nothing else is; on generated
MID-360 frames (the LiDAR pipeline end to end), a ball thrown from a standing person's hand from
any side is a fast track within two frames of its release, with its velocity, and people walking
past clutter or swinging a hand make no fast track."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.frames import rig_from_config
from aprebot.core.physics import GRAVITY_M_S2 as G_M_S2
from aprebot.perception.lidar.pipeline import LidarPerception
from aprebot.perception.lidar.split import split_at_hand
from test_lidar_perception import Box, Cylinder, Scene, Sphere, rig, run_scene  # noqa: F401 — rig: a fixture

TOUCH_Z_M = 0.22  # ground cut + 1.5 voxels above the floor at z = 0


@pytest.fixture(scope="module")
def sp(cfg):
    return cfg.lidar_tracking


# ------------------------------------------------------------------------ split_at_hand alone


def person_and_ball(rng, ball_old, ball_new, *, n_body=120):
    """Points (N, 3), stamps (N,) and labels (one cluster) of a person (axis at the origin, r 0.25,
    its side facing +x) seen over two frames (stamps 0-0.05 old, 0.05-0.1 new), with ball points
    ``ball_old`` (old stamps) and ``ball_new`` (new stamps), (k, 3) each."""
    th = rng.uniform(-1.2, 1.2, n_body)
    z = rng.uniform(0.15, 1.7, n_body)
    body = np.column_stack([0.25 * np.cos(th), 0.25 * np.sin(th), z])
    tb = rng.uniform(0.0, 0.1, n_body)
    pts = np.concatenate([body, ball_old, ball_new])
    t = np.concatenate([tb, rng.uniform(0.0, 0.045, len(ball_old)), rng.uniform(0.055, 0.1, len(ball_new))])
    return pts, t, np.zeros(len(t), dtype=np.int64)


def ball_at(rng, c, k=5, r=0.11):
    """``k`` points on the +x half of a ball of radius ``r`` centred at ``c``."""
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u[:, 0] = np.abs(u[:, 0])
    return np.asarray(c, dtype=float) + r * u


PERSON = (np.zeros((1, 2)), np.array([0.27]), np.array([0.05]))  # centre, radius, newest stamp seen


def test_the_moving_points_of_a_ball_thrown_from_the_hand_are_cut_off(sp):
    rng = np.random.default_rng(0)
    held = (0.33, 0.0, 1.3)
    pts, t, lab = person_and_ball(rng, ball_at(rng, held), ball_at(rng, (0.63, 0.05, 1.35)))
    out = split_at_hand(pts, t, lab, *PERSON, TOUCH_Z_M, sp)
    moved = np.arange(len(t)) >= len(t) - 5
    assert np.all(out[moved] == 1) and np.all(out[~moved] == 0)
    assert np.all(lab == 0)  # the input is left alone
    off = split_at_hand(pts, t, lab, *PERSON, TOUCH_Z_M, load_config(sets=["lidar_tracking.split_at_hand=false"]).lidar_tracking)
    assert np.all(off == 0)


@pytest.mark.parametrize("case", ["held", "unseen_before", "on_the_ground", "too_big", "not_a_person"])
def test_what_is_not_a_ball_just_thrown_stays_with_the_person(sp, case):
    rng = np.random.default_rng(1)
    held = (0.33, 0.0, 1.3)
    old, new = ball_at(rng, held), ball_at(rng, held)  # held: seen again where it was
    if case == "unseen_before":  # nothing stuck out before: a held ball seen after a gap is not judged
        old = np.zeros((0, 3))
        new = ball_at(rng, (0.6, 0.0, 1.3))
    elif case == "on_the_ground":  # another person's leg stepping in beside it
        new = np.column_stack([np.full(8, 0.75), np.zeros(8), np.linspace(0.12, 0.8, 8)])
    elif case == "too_big":  # a long thing moved in beside the person
        new = np.column_stack([np.full(8, 0.7), np.linspace(-0.5, 0.5, 8), np.full(8, 1.2)])
    pts, t, lab = person_and_ball(rng, old, new)
    if case == "not_a_person":  # a short cluster (a box) has no hand to cut
        pts = pts * np.array([1.0, 1.0, 0.4])
    out = split_at_hand(pts, t, lab, *PERSON, TOUCH_Z_M, sp)
    assert np.all(out == 0), case


# ------------------------------------------------------------------------ end to end


@dataclass
class HeldBall(Sphere):
    """A ball held still at ``p0`` until ``release_s``, then thrown at ``v`` (free flight)."""

    release_s: float = 1.0

    def center(self, t: float) -> np.ndarray:
        tau = max(0.0, t - self.release_s)
        c = np.asarray(self.p0, dtype=float) + np.asarray(self.v, dtype=float) * tau
        c[2] -= 0.5 * G_M_S2 * tau * tau
        return c


def thrower_scene(bearing_deg: float, speed: float, dist: float = 4.5, release_s: float = 1.3, seed: int = 0):
    """A person standing ``dist`` m from the robot at ``bearing_deg`` holding a ball (r 0.11 m)
    against its body at 1.3 m, thrown at the robot at ``speed`` m/s (horizontal) at ``release_s``."""
    a = math.radians(bearing_deg)
    u = np.array([-math.cos(a), -math.sin(a)])  # toward the robot
    axis = -u * dist
    held = axis + 0.33 * u
    person = Cylinder(p0=tuple(axis), r=0.25, h=1.7, n=300)
    ball = HeldBall(p0=(held[0], held[1], 1.3), v=(speed * u[0], speed * u[1], 1.0), r=0.11, n=20,
                    release_s=release_s)
    return person, ball, seed


def first_fast(cfg, rig, bearing_deg, speed, seed=0, t_end=1.9):
    """(first tick a track within 0.5 m of the ball faster than 2 m/s is reported − release (s),
    its velocity error then (m/s), reported fast tracks before the release)."""
    person, ball, seed = thrower_scene(bearing_deg, speed, seed=seed)
    perception = LidarPerception(cfg, rig)
    early = 0
    for t, out, _ in run_scene(perception, Scene(cfg, [person, ball], seed=seed), t_end):
        fast = np.linalg.norm(out.lidar.v, axis=1) > 2.0 if len(out.lidar) else np.zeros(0, dtype=bool)
        if t < ball.release_s:
            early += int(fast.sum())
            continue
        c = ball.center(t)
        v = np.asarray(ball.v, dtype=float) - np.array([0.0, 0.0, G_M_S2 * (t - ball.release_s)])
        for i in np.flatnonzero(fast):
            if np.linalg.norm(out.lidar.p[i, :2] - c[:2]) < 0.5:
                return t - ball.release_s, float(np.linalg.norm(out.lidar.v[i] - v)), early
    return math.inf, math.inf, early


@pytest.mark.integration
@pytest.mark.parametrize("bearing", [0.0, 90.0, 180.0, 250.0])
def test_a_ball_thrown_from_a_person_s_hand_is_fast_within_two_frames(cfg, rig, bearing):
    """Rear, lateral, front: 7 m/s. A frame arrives one period after its scan starts; the split's
    first detection is the first frame after the release, the fit's second the next one."""
    period = 1.0 / cfg.lidar.rate_hz
    dt, err, early = first_fast(cfg, rig, bearing, 7.0)
    assert early == 0
    assert dt <= 3 * period + 0.02, dt
    assert err < 1.5, err
    off, _, _ = first_fast(load_config(sets=["lidar_tracking.split_at_hand=false"]), rig, bearing, 7.0)
    assert dt <= off  # the split never makes it later


def test_a_slow_lob_from_the_hand_is_fast_too(cfg, rig):
    dt, err, early = first_fast(cfg, rig, 135.0, 3.5)
    assert early == 0 and dt <= 0.3 and err < 1.5, (dt, err)


# ------------------------------------------------------------------------ nothing else


@dataclass
class Hand(Sphere):
    """A hand swinging beside a walking person: its centre ``reach`` m to the side of the axis of
    ``person`` at 1.0 m, swinging along the walk ± ``amp`` m at ``freq`` Hz."""

    person: Cylinder = None
    reach: float = 0.4
    amp: float = 0.25
    freq: float = 1.0

    def center(self, t: float) -> np.ndarray:
        c = self.person.center(t)
        v = np.asarray(self.person.v, dtype=float)
        fwd = v / max(float(np.linalg.norm(v)), 1e-9)
        side = np.array([-fwd[1], fwd[0]])
        xy = c[:2] + self.reach * side + self.amp * math.sin(2 * math.pi * self.freq * t) * fwd
        return np.array([xy[0], xy[1], 1.0])


def fast_reports(cfg, rig, objects, t_end, seed=0) -> int:
    """Ticks with a track the fast-mover rule confirmed (a dodge on the robot), and reported
    tracks of a clutter object (none of the people) over the run."""
    perception = LidarPerception(cfg, rig)
    tracker = perception.pipeline.tracker
    n = 0
    people = [o for o in objects if isinstance(o, Cylinder)]
    for t, out, _ in run_scene(perception, Scene(cfg, objects, seed=seed), t_end):
        n += int(np.any(tracker.fast_run > 0))
        for p in out.lidar.p:
            n += int(min(np.hypot(*(o.center(t)[:2] - p[:2])) for o in people) > 0.6)
    return n


@pytest.mark.integration
@pytest.mark.parametrize("seed", [0, 1])
def test_people_walking_past_clutter_and_swinging_a_hand_make_no_fast_track(cfg, rig, seed):
    """A walker passing 0.1 m from a box on a table and from a standing person, another swinging a
    hand (0.4 m out, ± 0.25 m at 1 Hz: up to 1.6 m/s beside its 1.2 m/s walk)."""
    walker = Cylinder(p0=(-3.0, 2.2), v=(1.2, 0.0), r=0.25, h=1.7)
    shelf = Box(c=(0.0, 2.65), size=(0.3, 0.3, 0.3), z0=0.9, n=150)
    stander = Cylinder(p0=(1.5, 1.7), r=0.25, h=1.7)
    swinger = Cylinder(p0=(3.0, -2.5), v=(-1.2, 0.0), r=0.25, h=1.7)
    hand = Hand(p0=(0.0, 0.0, 0.0), r=0.06, n=25, person=swinger, amp=0.25, freq=1.0)
    assert fast_reports(cfg, rig, [walker, shelf, stander, swinger, hand], 5.0, seed=seed) == 0
