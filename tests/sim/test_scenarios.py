"""Scenario files and suites (aprebot_sim.scenarios.catalog): every shipped file loads and samples inside its
declared ranges, sampling is reproducible by seed, and broken files give FILE:LINE:COL errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aprebot_sim.actors.obstacles import Human, Static, Thrower
from aprebot_sim.scenarios.catalog import (
    CLUTTER_MIN_CLEARANCE_M, DEFAULT_SCENARIO, DEFAULT_SUITE, SUITES_FILE, ScenarioError,
    direction_label, list_scenarios, list_suites, load_scenario, load_suite, scenario_dir,
    schema_table,
)

SCENARIO_FILES = sorted(p for p in scenario_dir().glob("*.yaml") if p.name != SUITES_FILE)
SEEDS = range(20)


def _path_miss(o, robot_xy) -> float:
    """Closest approach (m, xy) of the straight path of a dynamic obstacle to the robot."""
    start = np.array(getattr(o, "start_xy_m", None) or o.start_m[:2])
    aim = np.array(getattr(o, "aim_xy_m", None) or o.aim_m[:2])
    d = (aim - start) / np.linalg.norm(aim - start)
    rel = np.asarray(robot_xy) - start
    return float(abs(rel[0] * d[1] - rel[1] * d[0]))


def test_the_shipped_folder_has_the_expected_scenarios():
    names = {i.name for i in list_scenarios()}
    assert {"front_human", "rear_human", "lateral_human", "accelerating_human", "thrown_ball_any",
            "rear_ball", "lateral_ball", "stick_leg", "stick_body", "crowd", "clutter_walk",
            "pause_and_lunge"} <= names
    assert len(SCENARIO_FILES) == len(names)
    for path in SCENARIO_FILES:
        assert path.read_text().startswith("#"), f"{path.name} must open with a comment"


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.stem)
def test_every_scenario_samples_inside_its_declared_ranges(path):
    spec = load_scenario(path)
    assert spec.name == path.stem and spec.description
    for seed in SEEDS:
        trial = spec.sample(seed)
        n = len(spec.entries)  # the throwers of its balls and sticks follow the entries
        roles = [o.role for o in trial.obstacles[:n]]
        assert [o.id for o in trial.obstacles] == list(range(1, len(trial.obstacles) + 1))
        assert [o.holds_id for o in trial.obstacles[n:] if isinstance(o, Thrower)] == \
            [o.id for o in trial.obstacles[:n] if o.kind in ("ball", "stick")]
        assert len(trial.obstacles) == n + sum(o.kind in ("ball", "stick") for o in trial.obstacles[:n])
        assert roles == sorted(roles, key=("threat", "distractor", "clutter").index)
        assert trial.primary.role == "threat" and trial.primary_id == 1
        assert trial.direction == direction_label(trial.primary_bearing_rad)
        rx, ry, yaw = trial.robot_start
        for o, e in zip(trial.obstacles, spec.entries):
            values = trial.sampled[o.id]
            assert list(values) == list(e.fields)
            for key, value in values.items():
                assert e.fields[key].contains(value), f"{e.label}.{key} = {value} out of range"
            p0 = o.state(0.0)[0]
            assert math.hypot(p0[0] - rx, p0[1] - ry) == pytest.approx(values["distance_m"])
            bearing = math.atan2(p0[1] - ry, p0[0] - rx) - yaw
            assert math.remainder(bearing - math.radians(values["direction_deg"]), 2 * math.pi) \
                == pytest.approx(0.0, abs=1e-9)
            if isinstance(o, Static):
                assert o.surface_distance_m(0.0, (rx, ry, 0.3)) >= CLUTTER_MIN_CLEARANCE_M
                continue
            miss = _path_miss(o, (rx, ry))
            if isinstance(o, Human):  # nobody walks through the clutter on the way in
                for box in (b for b in trial.obstacles if isinstance(b, Static)):
                    for s in np.arange(0.0, o.path_to_aim_m, 0.1):
                        p = o.state(0.0)[0] + s * np.array([*(np.subtract(o.aim_xy_m, o.start_xy_m)
                                                               / o.path_to_aim_m), 0.0])
                        assert box.surface_distance_m(0.0, p) > o.radius_m
            if o.role == "threat":
                assert miss == pytest.approx(abs(values["aim_offset_m"]), abs=1e-9)
                if isinstance(o, Human) and o.pause_window_s and o.pause_window_s[1] >= trial.duration_s:
                    # it stops short of the robot and stands there to the end: it must get there
                    assert o.pause_window_s[0] <= trial.duration_s - 1.0, "the threat stops too late"
                else:
                    assert o.aim_time_s <= trial.duration_s - 1.0, "the threat arrives too late"
            else:
                assert miss == pytest.approx(values["miss_m"]) and miss >= 2.0
        json.dumps(trial.to_json())


def test_sampling_is_reproducible_by_seed_and_differs_across_seeds():
    spec = load_scenario("crowd")
    a, b, c = spec.sample(7).to_json(), spec.sample(7).to_json(), spec.sample(8).to_json()
    assert a == b
    assert a != c
    assert a["obstacles"][0]["sampled"]["direction_deg"] != c["obstacles"][0]["sampled"]["direction_deg"]
    firsts = {round(spec.sample(s).sampled[1]["distance_m"], 9) for s in range(30)}
    assert len(firsts) == 30
    with pytest.raises(ValueError, match="seed"):
        spec.sample(-1)


def test_accelerating_humans_speed_up_before_reaching_the_robot():
    spec = load_scenario("accelerating_human")
    for seed in SEEDS:
        h = spec.sample(seed).primary
        assert isinstance(h, Human) and h.accel_s is not None
        assert h.speed2_m_s > h.speed_m_s
        remaining = h.path_to_aim_m - h.profile.distance(h.accel_s)
        assert remaining == pytest.approx(spec.sample(seed).sampled[1]["accel_distance_m"], abs=1e-6)
    rear = load_scenario("rear_human")
    share = np.mean([rear.sample(s).sampled[1]["accelerate"] for s in range(400)])
    assert 0.22 < share < 0.38  # p = 0.3


def test_pause_and_lunge_stops_short_of_the_robot_then_lunges():
    spec = load_scenario("pause_and_lunge")
    for seed in SEEDS:
        trial = spec.sample(seed)
        h, values = trial.primary, trial.sampled[1]
        assert isinstance(h, Human) and h.pause_window_s is not None and h.accel_s is None
        t_stop, t_go = h.pause_window_s
        assert 2.0 <= t_go - t_stop <= 4.0 and t_go - t_stop == pytest.approx(values["pause_s"])
        rx, ry, _ = trial.robot_start
        stand = h.state(0.5 * (t_stop + t_go))[0]
        assert h.state(t_stop)[0] == pytest.approx(stand) and h.state(t_go)[0] == pytest.approx(stand)
        assert np.linalg.norm(h.state(0.5 * (t_stop + t_go))[1]) == 0.0
        to_aim = math.hypot(h.aim_xy_m[0] - stand[0], h.aim_xy_m[1] - stand[1])
        assert to_aim == pytest.approx(values["pause_distance_m"], abs=1e-6)
        assert 1.4 <= math.hypot(stand[0] - rx, stand[1] - ry) <= 2.6  # ~1.5-2.5 m from the robot
        lunge = np.linalg.norm(h.state(t_go + 0.5)[1])
        assert 1.8 <= lunge <= 2.2 and lunge == pytest.approx(values["speed_m_s"] + values["speed_gain_m_s"])
        assert np.linalg.norm(h.state(t_stop - 1.0)[1]) == pytest.approx(values["speed_m_s"])
    suites = list_suites()
    assert "pause_and_lunge" in suites["full"] and "pause_and_lunge" not in suites["paper"]


def test_slow_humans_walk_slowly_from_every_side_and_some_stop_short_for_good():
    """``slow_human``: people at 0.15-0.5 m/s from any direction, starting outside 4 m; some stop
    1.0-2.0 m short of their aim point and stand there to the end of the trial; the others reach
    the robot within it. It is in ``full`` and is the ``slow`` suite."""
    spec = load_scenario("slow_human")
    directions, stoppers = set(), 0
    for seed in range(60):
        trial = spec.sample(seed)
        h, values = trial.primary, trial.sampled[1]
        assert isinstance(h, Human) and h.accel_s is None
        rx, ry, _ = trial.robot_start
        start = h.state(0.0)[0]
        assert math.hypot(start[0] - rx, start[1] - ry) > 4.0  # comes within 4 m while walking
        cruise = h.state(h.start_s + h.ramp_s + 0.5)[1]
        assert 0.15 <= np.linalg.norm(cruise) <= 0.5
        directions.add(trial.direction)
        if h.pause_window_s is None:
            assert h.aim_time_s <= trial.duration_s - 1.0
            continue
        stoppers += 1
        t_stop, t_go = h.pause_window_s
        assert t_stop <= trial.duration_s - 1.0 and t_go > trial.duration_s  # stands to the end
        stand = h.state(trial.duration_s)[0]
        assert np.linalg.norm(h.state(trial.duration_s)[1]) == 0.0
        assert 1.0 - 1e-6 <= math.hypot(h.aim_xy_m[0] - stand[0], h.aim_xy_m[1] - stand[1]) <= 2.0 + 1e-6
    assert directions == {"front", "left", "rear", "right"}
    assert 10 <= stoppers <= 40  # p = 0.4 of 60
    suites = list_suites()
    assert "slow_human" in suites["full"] and suites["slow"] == ["slow_human"]
    assert "slow_human" not in suites["paper"]


def test_pause_keys_are_checked(tmp_path):
    text = GOOD + "    pause_s: 2.0\n    pause_distance_m: 3.8\n"
    path = _write(tmp_path, text)
    (error,) = _errors(path)
    assert error == (f"{path}:{_at(text, '3.8')}: obstacles[0].pause_distance_m: leaves 0.20 m of path "
                     "before the stop (distance_m from 4 m); walking at up to 1 m/s needs 0.40 m to speed up "
                     "and slow down: start farther out or stop closer to the aim point")
    text = GOOD + "    pause_s: {uniform: [-1.0, 2.0]}\n"
    path = _write(tmp_path, text)
    (error,) = _errors(path)
    assert error == f"{path}:{_at(text, '-1.0')}: obstacles[0].pause_s.uniform[0]: expected a number in [0, 30], found -1.0"
    # no pause by default: the distance alone is fine
    assert load_scenario(_write(tmp_path, GOOD + "    pause_distance_m: 3.8\n")).sample(0).primary.pause_window_s is None


def test_robot_start_pose_turns_the_placements():
    spec = load_scenario("accelerating_human")
    yaws = {round(spec.sample(s).robot_start.yaw_rad, 6) for s in SEEDS}
    assert len(yaws) == len(SEEDS)  # the bearing check above holds relative to each heading


def test_default_scenario_is_a_rear_approach():
    spec = load_scenario(DEFAULT_SCENARIO)
    assert {spec.sample(s).direction for s in SEEDS} == {"rear"}


def test_suites_name_existing_scenarios_and_balance_them():
    names = {i.name for i in list_scenarios()}
    suites = list_suites()
    assert {"paper", "quick", "blind_zone", DEFAULT_SUITE} <= set(suites)
    for scenarios in suites.values():
        assert scenarios and set(scenarios) <= names
    paper = load_suite("paper")
    n = len(paper)
    for i in (0, 1, n, 2 * n + 3):
        t = paper.trial(i, base_seed=100)
        assert t.scenario == paper.scenarios[i % n].name and t.seed == 100 + i
    trials = [paper.trial(i, 0) for i in range(20 * n)]
    assert {t.direction for t in trials} == {"front", "left", "rear", "right"}
    assert {t.primary.kind for t in trials} == {"human", "ball", "stick"}
    heights = [t.primary.height_m for t in trials if t.primary.kind == "stick"]
    assert min(heights) < 0.3 < max(heights)  # leg and body height
    blind = load_suite("blind_zone")
    for i in range(40):
        bearing = math.degrees(blind.trial(i, 0).primary_bearing_rad)
        assert abs(bearing) > 34.5 + 20  # well outside the 69 deg camera view


def test_direction_labels():
    deg = {0: "front", 90: "left", 180: "rear", 270: "right", -90: "right", -180: "rear",
           45: "front", 46: "left", 135: "left", 136: "rear", 225: "rear", 226: "right",
           315: "right", 316: "front", 360: "front", -44: "front"}
    for d, label in deg.items():
        assert direction_label(math.radians(d)) == label, d


def test_unknown_names_list_what_exists():
    with pytest.raises(ScenarioError) as exc:
        load_scenario("rear_humen")
    text = str(exc.value)
    assert "unknown scenario 'rear_humen' (did you mean 'rear_human'?)" in text
    for info in list_scenarios():
        assert info.name in text
    assert "suites" not in text.split("available:")[1]
    with pytest.raises(ScenarioError, match=r"unknown suite 'papr' \(did you mean 'paper'\?\); "
                                            r"available: paper, quick"):
        load_suite("papr")


def test_schema_table_documents_every_key():
    table = schema_table()
    for key in ("speed_m_s", "aim_offset_m", "miss_m", "launch_height_m", "stroke_m", "yaw_deg", "pause_s",
                "pause_distance_m"):
        assert key in table
    assert "(0, 3]" in table  # human speed range


# ------------------------------------------------------------------------------ bad files

GOOD = """\
# test scenario
name: bad
description: a test
duration_s: 8.0
obstacles:
  - kind: human
    direction_deg: {uniform: [150, 210]}
    distance_m: 4.0
    speed_m_s: 1.0
"""


def _write(tmp_path: Path, text: str, name: str = "bad") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


def _at(text: str, needle: str, occurrence: int = 0) -> str:
    """``LINE:COL`` (1-based) of ``needle`` in ``text``."""
    i = -1
    for _ in range(occurrence + 1):
        i = text.index(needle, i + 1)
    line = text.count("\n", 0, i) + 1
    return f"{line}:{i - (text.rfind(chr(10), 0, i) + 1) + 1}"


def _errors(path: Path) -> list[str]:
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    return exc.value.messages


def test_good_test_file_loads(tmp_path):
    spec = load_scenario(_write(tmp_path, GOOD))
    assert spec.sample(0).primary.kind == "human"


@pytest.mark.parametrize("old, new, needle, message", [
    ("speed_m_s: 1.0", "sped_m_s: 1.0", "sped_m_s",
     "obstacles[0].sped_m_s: unknown key for a threat human (did you mean 'speed_m_s'?)"),
    ("speed_m_s: 1.0", "speed_m_s: 3.5", "3.5",
     "obstacles[0].speed_m_s: expected a number in (0, 3], found 3.5"),
    ("distance_m: 4.0", "distance_m: {uniform: [6.0, 4.0]}", "[6.0",
     "obstacles[0].distance_m.uniform: uniform needs lo <= hi, found [6.0, 4.0]"),
    ("distance_m: 4.0", "distance_m: {normal: [4.0, 1.0]}", "{normal",
     "obstacles[0].distance_m: a distribution is {uniform: [lo, hi]} or {choice: [...]}, "
     "found keys normal"),
    ("distance_m: 4.0", "distance_m: {choice: [3.0, 4.0], p: [0.5]}", "[0.5]",
     "obstacles[0].distance_m.p: p takes 2 non-negative numbers (one per choice), found a list of 1"),
    ("distance_m: 4.0", "distance_m: {choice: [3.0, 4.0], p: [0.5, 0.6]}", "[0.5, 0.6]",
     "obstacles[0].distance_m.p: p must sum to 1, found 1.1"),
    ("distance_m: 4.0", "distance_m: {uniform: [4.0]}", "[4.0]",
     "obstacles[0].distance_m.uniform: uniform takes [lo, hi], found a list of 1"),
    ("speed_m_s: 1.0", "speed_m_s: fast", "fast",
     "obstacles[0].speed_m_s: expected a number in (0, 3], found 'fast'"),
    ("speed_m_s: 1.0", "speed_m_s: 1.0\n    accelerate: {uniform: [0, 1]}", "[0, 1]",
     "obstacles[0].accelerate.uniform: uniform needs a number field; for true/false write "
     "{choice: [...]}"),
    ("speed_m_s: 1.0", "speed_m_s: 1.0\n    accelerate: yes please", "yes please",
     "obstacles[0].accelerate: expected a boolean, found 'yes please'"),
    ("kind: human", "kind: humna", "humna",
     "obstacles[0].kind: expected one of human, ball, stick, found 'humna' (did you mean 'human'?)"),
    ("duration_s: 8.0", "duraton_s: 8.0", "duraton_s",
     "duraton_s: unknown key (did you mean 'duration_s'?)"),
    ("duration_s: 8.0", "duration_s: -1", "-1",
     "duration_s: expected a number in (0, 120], found -1"),
    ("duration_s: 8.0", "duration_s: 8.0\nrobot: {yaw: 10}", "yaw",
     "robot.yaw: unknown key (did you mean 'yaw_deg'?)"),
    ("name: bad", "name: other", "other", "name: 'other' must match the file name 'bad'"),
    ("distance_m: 4.0", "distance_m: {choice: [3.0, {uniform: [2.0, 50.0]}]}", "50.0",
     "obstacles[0].distance_m.choice[1].uniform[1]: expected a number in [1, 30], found 50.0"),
])
def test_a_broken_file_names_file_line_col_and_field(tmp_path, old, new, needle, message):
    text = GOOD.replace(old, new)
    assert text != GOOD
    path = _write(tmp_path, text)
    errors = _errors(path)
    assert any(e.startswith(f"{path}:{_at(text, needle)}: {message}") for e in errors), errors


def test_a_missing_key_is_reported_at_its_mapping(tmp_path):
    text = GOOD.replace("    speed_m_s: 1.0\n", "")
    path = _write(tmp_path, text)
    assert _errors(path) == [f"{path}:{_at(text, 'kind')}: obstacles[0].speed_m_s: missing "
                             "([m/s] walking speed)"]


def test_every_problem_is_reported_at_once(tmp_path):
    text = GOOD.replace("speed_m_s: 1.0", "speed_m_s: 9.0\n    colour: red").replace(
        "duration_s: 8.0", "duration_s: 0")
    errors = _errors(_write(tmp_path, text))
    assert len(errors) == 3
    assert any("duration_s" in e for e in errors) and any("colour" in e for e in errors)


def test_yaml_syntax_error_has_its_position(tmp_path):
    text = GOOD.replace("distance_m: 4.0", "distance_m: [4.0")
    path = _write(tmp_path, text)
    (error,) = _errors(path)
    assert error.startswith(f"{path}:") and "YAML error" in error
    line = int(error.split(":")[1])
    assert 8 <= line <= 10


def test_distractor_and_cross_field_rules(tmp_path):
    text = GOOD + """\
distractors:
  - kind: human
    direction_deg: 90
    distance_m: 1.5
    miss_m: {uniform: [1.0, 3.0]}
    side: middle
    aim_offset_m: 0.2
    speed_m_s: 1.0
clutter:
  - kind: box
    direction_deg: 0
    distance_m: 0.8
    length_m: 1.0
    width_m: 1.0
    height_m: 0.5
"""
    path = _write(tmp_path, text)
    errors = "\n".join(_errors(path))
    assert f"{path}:{_at(text, '1.0, 3.0')}: distractors[0].miss_m.uniform[0]: expected a number " \
           "in [2, 20], found 1.0" in errors
    assert "distractors[0].side: expected one of 'left', 'right', found 'middle'" in errors
    assert "distractors[0].aim_offset_m: unknown key for a distractor human (a distractor " \
           "passes at miss_m on a side" in errors
    assert f"{path}:{_at(text, 'kind: box')}: clutter[0]: the box can come " \
           "within 0.30 m of the robot's start" in errors


def test_suites_file_errors(tmp_path):
    _write(tmp_path, GOOD)
    (tmp_path / SUITES_FILE).write_text("# suites\nmine:\n  scenarios: [bad, badd]\n  descr: x\n")
    with pytest.raises(ScenarioError) as exc:
        list_suites(tmp_path)
    text = str(exc.value)
    assert f"{tmp_path / SUITES_FILE}:3:20: mine.scenarios[1]: unknown scenario 'badd' " \
           "(did you mean 'bad'?); available: bad" in text
    assert "mine.descr: unknown key (did you mean 'description'?)" in text
    (tmp_path / SUITES_FILE).write_text("mine:\n  scenarios: [bad]\n")
    suite = load_suite("mine", tmp_path)
    assert suite.trial(3, 10).seed == 13 and suite.trial(3, 10).scenario == "bad"
