"""The turn-direction latch near ±π: a target straight behind is turned to one
way, not dithered at; a target clearly on the other side, a new target or a lost one turn the
short way again. Unit tests of :class:`TurnLatch`, then the shipped tree on scripted frames."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.core.messages import RobotState
from aprebot.decision.turn import TurnLatch
from testkit import controller, frame

LATCH = 0.3  # reorient.turn_latch_rad in config/default.yaml


def walker_at(bearing_deg: float, tid: int = 7, dist_m: float = 3.0):
    """A LiDAR track row at ``bearing_deg`` (W, robot at the origin facing +x) walking at the robot."""
    b = math.radians(bearing_deg)
    p = [dist_m * math.cos(b), dist_m * math.sin(b), 0.8]
    v = [-0.8 * math.cos(b), -0.8 * math.sin(b), 0.0]
    return (tid, p, v, 0.3)


# ---------------------------------------------------------------- TurnLatch alone


def test_latch_keeps_the_direction_taken_within_the_band():
    latch = TurnLatch(LATCH)
    assert latch.error(1, math.radians(179)) == pytest.approx(math.radians(179))
    e = latch.error(1, math.radians(-179))
    assert e == pytest.approx(math.radians(181))  # the same bearing, measured the way it turns
    assert latch.error(1, math.radians(-175)) > 0


def test_latch_lets_go_when_the_error_is_clearly_on_the_other_side():
    latch = TurnLatch(LATCH)
    latch.error(1, math.radians(179))
    clear = -(math.pi - LATCH) + 0.01  # just inside the short-way region on the other side
    assert latch.error(1, clear) == pytest.approx(clear)
    assert latch.error(1, math.radians(-179)) < 0  # and the new direction is latched


def test_latch_forgets_on_a_new_target_and_on_reset():
    latch = TurnLatch(LATCH)
    latch.error(1, math.radians(179))
    assert latch.error(2, math.radians(-179)) < 0  # another target: short way
    latch.reset()
    assert latch.error(2, math.radians(179)) > 0


def test_latch_zero_is_the_plain_short_way_and_bad_bands_are_refused():
    latch = TurnLatch(0.0)
    assert latch.error(1, math.radians(179)) > 0
    assert latch.error(1, math.radians(-179)) < 0
    with pytest.raises(ValueError, match="turn latch"):
        TurnLatch(-0.1)


# ---------------------------------------------------------------- the shipped tree


def alternating(n: int, tid: int = 7):
    """n frames, the target at +179°, −179°, +179°, ... (track noise on a target straight behind)."""
    return [frame(t=0.02 * k, lidar=[walker_at(179.0 if k % 2 == 0 else -179.0, tid)]) for k in range(n)]


def test_a_target_alternating_between_179_and_minus_179_deg_is_turned_to_one_way():
    c = controller()
    rates = [c.step(f).yaw_rate for f in alternating(20)]
    assert all(r > 0.0 for r in rates), rates  # +179° came first: CCW throughout
    assert [c.step(f).behaviour for f in alternating(1)] == ["reorient"]


def test_without_the_latch_the_same_frames_dither():
    """The baseline the latch fixes (+2 rad/s at 179°, −2 rad/s at −179°)."""
    c = controller(sets=["reorient.turn_latch_rad=0.0"])
    rates = np.array([c.step(f).yaw_rate for f in alternating(6)])
    assert np.all(np.sign(rates) == [1, -1, 1, -1, 1, -1])


def test_a_target_that_moves_clearly_to_the_other_side_flips_the_turn():
    c = controller()
    frames = alternating(6) + [frame(t=0.02 * (6 + k), lidar=[walker_at(-150.0)]) for k in range(3)]
    rates = [c.step(f).yaw_rate for f in frames]
    assert all(r > 0 for r in rates[:6])
    assert all(r < 0 for r in rates[6:]), rates  # -150° is clearly on the CW side: the short way


def test_a_new_target_or_a_lost_one_resets_the_latch():
    c = controller()
    for f in alternating(4):
        c.step(f)
    # the track dies and another appears at -179°: its own short way (CW)
    d = c.step(frame(t=0.1, lidar=[walker_at(-179.0, tid=8)]))
    assert d.target_id == 8 and d.yaw_rate < 0
    # target 8 swings to +179° (latched CW, it keeps turning CW) ...
    d = c.step(frame(t=0.12, lidar=[walker_at(179.0, tid=8)]))
    assert d.yaw_rate < 0
    # ... is lost for a tick, and comes back at +179°: no stale direction, the short way (CCW)
    c.step(frame(t=0.14))
    d = c.step(frame(t=0.16, lidar=[walker_at(179.0, tid=8)]))
    assert d.target_id == 8 and d.yaw_rate > 0


def test_the_latch_follows_the_robots_own_turn():
    """Closed over the robot's yaw: the robot turns CCW toward a target at 179°; as it turns the
    error shrinks on the latched side and never crosses over, however the track jitters."""
    c = controller()
    yaw, dt = 0.0, 0.02
    rng = np.random.default_rng(0)
    rates = []
    for k in range(40):
        bearing = 179.0 + float(rng.normal(0.0, 1.5))  # ±1.5° track noise around straight behind
        robot = RobotState(np.array([0.0, 0.0, 0.3]), np.zeros(3), yaw)
        d = c.step(frame(t=dt * k, robot=robot, lidar=[walker_at(bearing)]))
        rates.append(d.yaw_rate)
        yaw += d.yaw_rate * dt
    assert all(r > 0 for r in rates[:10]), rates[:10]
    assert yaw > 1.0  # it really turned toward the target, the one way


def test_track_keeps_its_turn_direction_near_pi_too():
    """Track's turn term uses the same latch (a camera bearing near ±π, e.g. a mismatched track)."""
    c = controller(sets=["reorient.track_deadband_rad=0.0"])
    rates = []
    for k in range(6):
        row = walker_at(179.0 if k % 2 == 0 else -179.0)
        rates.append(c.step(frame(t=0.02 * k, lidar=[row], camera=[row])).yaw_rate)
    assert all(r > 0 for r in rates), rates
