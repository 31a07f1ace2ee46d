"""Decision branches of the shipped trees on scripted perception (open and closed loop)."""

import io
import json
import math

import numpy as np
import pytest

from aprebot.core import keys
from aprebot.core.log import configure_logging
from aprebot.core.messages import RobotState
from aprebot.eval.rehearsal.scripted import IdealCamera, Rehearsal, ScriptedObstacle
from testkit import TREES, controller, frame

YAW_LIMIT = 2.0  # reorient.max_yaw_rate_rad_s in config/default.yaml


def test_nothing_around_scans_with_zero_command():
    c = controller()
    for k in range(5):
        d = c.step(frame(t=0.02 * k))
        assert d.behaviour == "scan" and d.target_id is None
        assert d.yaw_rate == 0.0 and d.beta == 0.0 and np.all(d.v_cmd == 0.0)
        assert d.threat == 0.0 and d.threat_lidar == 0.0


@pytest.mark.parametrize("bearing_deg, sign", [(170.0, +1), (-170.0, -1), (120.0, +1), (-100.0, -1)])
def test_obstacle_outside_the_camera_view_reorients_the_short_way_round(bearing_deg, sign):
    b = math.radians(bearing_deg)
    p = [3 * math.cos(b), 3 * math.sin(b), 0.8]
    v = [-0.8 * math.cos(b), -0.8 * math.sin(b), 0.0]  # walking at the robot
    d = controller().step(frame(lidar=[(7, p, v, 0.3)]))
    assert d.behaviour == "reorient" and d.target_id == 7
    assert np.sign(d.yaw_rate) == sign
    assert 0.0 < abs(d.yaw_rate) <= YAW_LIMIT


def test_rear_approach_closed_loop_turns_within_the_limit_and_fades_once_the_camera_has_it():
    walker = ScriptedObstacle(1, (-3.5, 0.3, 0.9), (0.6, 0.0, 0.0), 0.3)
    # a radial retreat keeps the walker's bearing: the turn alone is measured (an escape steps aside)
    steps = Rehearsal([walker]).run(controller(sets=["retreat.direction=radial"]), 4.0)
    rates = np.array([s.decision.yaw_rate for s in steps])
    seen = np.array([len(s.frame.camera) > 0 for s in steps])
    assert np.all(np.abs(rates) <= YAW_LIMIT + 1e-12)
    assert steps[0].decision.behaviour == "reorient" and not seen[0]
    first_seen = int(np.argmax(seen))
    assert 0 < first_seen and seen[first_seen:].all(), "the camera acquires the target and keeps it"
    assert np.abs(rates[:first_seen]).max() == pytest.approx(YAW_LIMIT)  # turning hard while blind
    seen_rates = np.abs(rates[first_seen:])
    assert seen_rates[0] < 0.5 * YAW_LIMIT  # the reorientation term drops out on acquisition
    assert np.all(np.diff(seen_rates) <= 1e-9)  # and the centring turn fades monotonically
    assert seen_rates[75:].max() < 0.1 * YAW_LIMIT  # to almost nothing 1.5 s later
    after = {s.decision.behaviour for s in steps[first_seen:]}
    assert "reorient" not in after and after <= {"track", "retreat", "reflex"}


def test_turning_fades_as_the_camera_threat_catches_up_with_the_lidar_threat(make_controller):
    """With the target in view, the reorientation term is k_psi·[T^L_max − T^C]₊: it vanishes at T^C ≥ T^L."""
    c = make_controller(sets=["reorient.track_gain_1_s=0.0"])  # isolate the gap term
    robot = RobotState.at_rest()
    p, v = [2.0, 1.0, 0.8], [-1.0, -0.5, 0.0]  # 27° left, in view
    lidar = [(3, p, v, 0.3)]
    d_gap = c.step(frame(robot=robot, lidar=lidar, camera=[(3, p, [-0.2, -0.1, 0.0], 0.3)]))
    d_none = c.step(frame(t=0.02, robot=robot, lidar=lidar, camera=[(3, p, v, 0.3)]))
    assert {d_gap.behaviour, d_none.behaviour} <= {"track", "retreat"}  # in view: no reorientation
    assert d_gap.yaw_rate > 0.0
    assert d_none.yaw_rate == pytest.approx(0.0, abs=1e-12)


def test_slow_approach_retreats_and_the_distance_grows():
    walker = ScriptedObstacle(1, (1.5, 0.0, 0.9), (-0.2, 0.0, 0.0), 0.3)  # ahead, 0.2 m/s
    steps = Rehearsal([walker]).run(controller(sets=["retreat.direction=radial"]), 4.0)
    behaviours = [s.decision.behaviour for s in steps]
    assert behaviours[0] == "retreat" and set(behaviours) <= {"retreat", "track"}
    assert max(s.decision.beta for s in steps) < 0.2  # a slow approach never calls for the reflex
    d0 = steps[0].decision
    assert d0.v_cmd[0] < 0 and abs(d0.v_cmd[1]) < 1e-9  # straight back, away from the obstacle ahead
    dist = np.array([s.clearance_m[1] for s in steps])
    assert np.all(np.diff(dist) > 0)  # retreat (k_r_min 0.3 m/s) outpaces the walker (0.2 m/s)
    assert dist[-1] > dist[0] + 0.3  # standing still, it would have closed to 0.7 m


def test_fast_approach_hands_over_to_the_reflex():
    # a ball 2.5 m to the left, flying at the robot at 6 m/s
    d = controller().step(frame(lidar=[(5, [0.0, 2.5, 0.4], [0.0, -6.0, 0.0], 0.12)]))
    assert d.behaviour == "reflex" and d.beta > 0.95
    assert np.linalg.norm(d.v_cmd) > 0.9  # near the reflex speed limit (1 m/s)
    assert abs(d.v_cmd[0]) > abs(d.v_cmd[1])  # the ball comes along y: the sidestep is along x


def test_reflex_sidesteps_off_the_obstacle_path_to_the_robots_side():
    # a ball from ahead whose path passes 0.15 m to the robot's left: step right (vy < 0)
    d = controller().step(frame(lidar=[(5, [2.2, 0.15, 0.4], [-6.0, 0.0, 0.0], 0.12)]))
    assert d.behaviour == "reflex" and d.v_cmd[1] < -0.5
    # mirrored: path to the right, step left
    d = controller().step(frame(lidar=[(5, [2.2, -0.15, 0.4], [-6.0, 0.0, 0.0], 0.12)]))
    assert d.behaviour == "reflex" and d.v_cmd[1] > 0.5


def test_approaching_obstacle_is_chosen_over_the_same_obstacle_receding():
    lidar = [(1, [2.5, 0.5, 0.8], [1.0, 0.2, 0.0], 0.3), (2, [-2.5, -0.5, 0.8], [-1.0, -0.2, 0.0], 0.3)]
    lidar[1] = (2, [-2.5, -0.5, 0.8], [1.0, 0.2, 0.0], 0.3)  # id 2 comes at the robot, id 1 leaves
    d = controller().step(frame(lidar=lidar))
    assert d.target_id == 2 and d.behaviour == "reorient"


def test_static_obstacle_close_by_is_a_threat_and_is_retreated_from():
    # β band set high so this threat (~0.43) stays below the reflex: the retreat branch is tested
    band = ["beta.threat_low=0.5", "beta.threat_high=1.2", "reflex.trigger_beta=0.5"]
    d = controller(sets=band).step(frame(lidar=[(9, [0.0, -0.9, 0.8], [0.0, 0.0, 0.0], 0.3)]))
    assert d.target_id == 9 and d.threat > 0.3
    assert d.behaviour == "reorient" and d.yaw_rate < 0  # out of view on the right: turn right to see it
    assert d.v_cmd[1] > 0.25  # and meanwhile retreat to the left
    p = [1.0, -0.2, 0.8]  # the same, ahead and in view
    d = controller(sets=band).step(frame(lidar=[(9, p, [0, 0, 0], 0.3)], camera=[(9, p, [0, 0, 0], 0.3)]))
    assert d.behaviour == "retreat" and d.v_cmd[0] < -0.25


def test_commands_do_not_go_stale_when_the_threat_disappears():
    c = controller()
    d = c.step(frame(lidar=[(5, [0.0, 2.5, 0.4], [0.0, -6.0, 0.0], 0.12)]))
    assert d.behaviour == "reflex"
    d = c.step(frame(t=0.02))
    assert d.behaviour == "scan" and np.all(d.v_cmd == 0.0) and d.yaw_rate == 0.0 and d.beta == 0.0


def test_non_finite_robot_state_holds_still_and_recovers():
    c = controller()
    bad = RobotState(np.array([np.nan, 0.0, 0.3]), np.zeros(3), 0.0)
    d = c.step(frame(robot=bad, lidar=[(5, [0.0, 2.5, 0.4], [0.0, -6.0, 0.0], 0.12)]))
    assert d.behaviour == "scan" and d.target_id is None and np.all(d.v_cmd == 0.0) and d.yaw_rate == 0.0
    d = c.step(frame(t=0.02, lidar=[(5, [0.0, 2.5, 0.4], [0.0, -6.0, 0.0], 0.12)]))
    assert d.behaviour == "reflex"


def test_corrupt_tracks_are_dropped_and_the_rest_still_decide():
    c = controller()
    lidar = [
        (1, [np.nan, 1.0, 0.5], [0.0, 0.0, 0.0], 0.3),
        (2, [1.0, 1.0, 0.5], [np.inf, 0.0, 0.0], 0.3),
        (3, [1.0, 1.0, 0.5], [80.0, 0.0, 0.0], 0.3),  # faster than inputs.max_track_speed_m_s
        (5, [1.0, 1.0, 0.5], [0.0, 0.0, 0.0], np.inf),
        (6, [90.0, 0.0, 0.5], [-1.0, 0.0, 0.0], 0.3),  # beyond inputs.max_track_range_m
        (4, [0.0, 3.0, 0.8], [0.0, -0.8, 0.0], 0.3),
    ]
    d = c.step(frame(lidar=lidar))
    assert d.target_id == 4 and math.isfinite(d.threat) and np.all(np.isfinite(d.v_cmd))
    assert list(c.read(keys.LIDAR_TRACKS).ids) == [4]


def test_dead_target_switches_at_once_in_the_full_tree():
    c = controller()
    a = (1, [0.0, 3.0, 0.8], [0.0, -1.0, 0.0], 0.3)
    b = (2, [0.0, -4.0, 0.8], [0.0, 0.5, 0.0], 0.3)
    assert c.step(frame(lidar=[a, b])).target_id == 1
    assert c.step(frame(t=0.02, lidar=[b])).target_id == 2


def test_without_reorientation_the_robot_never_turns_toward_an_unseen_target():
    c = controller(TREES / "ablation_no_reorient.yaml")
    walker = ScriptedObstacle(1, (-4.0, 0.0, 0.9), (0.6, 0.0, 0.0), 0.3)
    steps = Rehearsal([walker]).run(c, 3.0)
    assert all(s.decision.yaw_rate == 0.0 for s in steps)
    assert all(s.decision.behaviour != "reorient" for s in steps)
    assert {s.decision.behaviour for s in steps} & {"retreat", "reflex"}


def test_without_threat_the_fixed_ttc_rule_schedules_retreat_and_reflex():
    c = controller(TREES / "ablation_no_threat.yaml")
    # TTC = 8 s: beyond ttc_rule.engage_ttc_s (5 s): no target
    assert c.step(frame(lidar=[(1, [8.0, 0, 0.8], [-1.0, 0, 0], 0.3)])).target_id is None
    # TTC = 2 s: retreat at the fixed speed, no reflex
    ball = (1, [4.0, 0, 0.8], [-2.0, 0, 0], 0.3)
    d = c.step(frame(t=0.02, lidar=[ball], camera=[ball]))
    assert d.behaviour == "retreat" and d.beta == 0.0
    assert np.linalg.norm(d.v_cmd) == pytest.approx(0.5)  # ttc_rule.retreat_speed_m_s
    assert abs(d.v_cmd[1]) == pytest.approx(0.5)  # escaping a fast mover: out of its path, sideways
    # TTC = 0.5 s: the reflex takes over completely
    d = c.step(frame(t=0.04, lidar=[(1, [2.0, 0, 0.8], [-4.0, 0, 0], 0.3)]))
    assert d.behaviour == "reflex" and d.beta == 1.0


def test_without_threat_the_target_is_the_shortest_ttc_not_the_highest_threat():
    c = controller(TREES / "ablation_no_threat.yaml")
    near_slow = (1, [1.2, 0.0, 0.8], [-0.3, 0.0, 0.0], 0.3)  # TTC 4 s, high proximity threat
    far_fast = (2, [0.0, 6.0, 0.8], [0.0, -3.0, 0.0], 0.3)  # TTC 2 s
    assert controller().step(frame(lidar=[near_slow, far_fast])).target_id == 1
    assert c.step(frame(lidar=[near_slow, far_fast])).target_id == 2


def test_one_structured_log_event_per_decision_change():
    stream = io.StringIO()
    configure_logging("info", json=True, stream=stream)
    try:
        walker = ScriptedObstacle(1, (-5.0, 0.3, 0.9), (0.5, 0.0, 0.0), 0.3)
        steps = Rehearsal([walker]).run(controller(), 5.0)
    finally:
        configure_logging("warning")
    events = [json.loads(line) for line in stream.getvalue().splitlines()]
    decisions = [e for e in events if e["event"] == "decision"]
    changes = sum(
        1 for i, s in enumerate(steps)
        if i == 0 or (s.decision.behaviour, s.decision.target_id)
        != (steps[i - 1].decision.behaviour, steps[i - 1].decision.target_id)
    )
    assert len(decisions) == changes >= 2
    assert {"behaviour", "target", "threat", "beta", "t"} <= set(decisions[0])
    assert decisions[0]["behaviour"] == "reorient" and decisions[0]["target"] == 1


def test_logging_is_quiet_by_default():
    stream = io.StringIO()
    configure_logging("warning", stream=stream)
    try:
        controller().step(frame(lidar=[(1, [0.0, 3.0, 0.8], [0.0, -1.0, 0.0], 0.3)]))
    finally:
        configure_logging("warning")
    assert stream.getvalue() == ""


def test_two_controllers_do_not_share_blackboard_state():
    a, b = controller(), controller()
    da = a.step(frame(lidar=[(1, [0.0, 3.0, 0.8], [0.0, -1.0, 0.0], 0.3)]))
    db = b.step(frame())
    assert da.target_id == 1 and db.target_id is None
    assert a.read(keys.TARGET_ID) == 1 and b.read(keys.TARGET_ID) is None


def test_ideal_camera_field_of_view():
    cam = IdealCamera()
    robot = RobotState.at_rest()
    assert cam.sees(robot, np.array([3.0, 0.5, 0.5]))
    assert not cam.sees(robot, np.array([-3.0, 0.0, 0.5]))
    assert not cam.sees(robot, np.array([1.0, 1.0, 0.5]))  # 45° > half of 69°
