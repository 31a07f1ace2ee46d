"""The people who hold balls and sticks (aprebot_sim.actors.obstacles.Thrower): where they stand, that they
never move, how scenarios add them (and ``thrower: false`` leaves them out), and that a world with
one steps with the thrower standing still."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot_sim.actors.obstacles import THROWER_BALL_SINK_M, THROWER_HAND_M, Ball, Static, Stick, Thrower
from aprebot_sim.scenarios.catalog import CLUTTER_MIN_CLEARANCE_M, SUITES_FILE, load_scenario, scenario_dir

TIMES_S = np.linspace(0.0, 8.0, 81)
HELD_XY_M = 0.25 + 0.11 + 0.05  # a held ball's centre lies within this of the thrower's axis (xy)
SCENARIO_FILES = sorted(p for p in scenario_dir().glob("*.yaml") if p.name != SUITES_FILE)


def _u(start_xy, aim_xy) -> np.ndarray:
    d = np.subtract(aim_xy, start_xy)
    return d / np.linalg.norm(d)


@pytest.fixture
def ball():
    return Ball(id=1, start_m=(4.0, -1.0, 1.3), aim_m=(0.0, 0.2, 0.3), speed_m_s=5.0, start_s=1.5)


@pytest.fixture
def stick():
    return Stick(id=2, start_xy_m=(-1.5, 0.5), aim_xy_m=(0.0, 0.0), height_m=0.25, speed_m_s=2.0,
                 start_s=1.0, length_m=1.2)


def test_a_ball_thrower_stands_behind_the_release_point_facing_the_throw(ball):
    t = Thrower.holding(ball, 5)
    u = _u(ball.start_m[:2], ball.aim_m[:2])
    np.testing.assert_allclose(t.xy_m, np.array(ball.start_m[:2]) - 0.33 * u, atol=1e-12)
    assert 0.25 + ball.radius_m - THROWER_BALL_SINK_M == pytest.approx(0.33)
    assert (t.id, t.holds_id, t.kind, t.role, t.dynamic) == (5, 1, "human", "distractor", True)
    assert (t.height_m, t.radius_m, t.pelvis_height_m) == (1.7, 0.25, 0.9)
    # body x axis along u: yaw = atan2(u_y, u_x), quat (w, x, y, z) about z
    yaw = math.atan2(u[1], u[0])
    np.testing.assert_allclose(t.quat(0.0), [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)], atol=1e-12)
    (g,) = t.shape
    assert g.type == "capsule" and g.size == (0.25, 0.6)
    assert g.pos[2] - g.size[1] - g.size[0] == pytest.approx(-0.9)  # its feet on z = 0
    assert g.pos[2] + g.size[1] + g.size[0] == pytest.approx(0.8)  # its head at 1.7 m


def test_a_stick_holder_stands_at_the_shaft_s_back_end(stick):
    t = Thrower.holding(stick, 3)
    u = _u(stick.start_xy_m, stick.aim_xy_m)
    back = np.array(stick.start_xy_m) - stick.length_m * u
    np.testing.assert_allclose(t.xy_m, np.array(stick.start_xy_m) - (stick.length_m + 0.28) * u, atol=1e-12)
    assert t.radius_m + THROWER_HAND_M == pytest.approx(0.28)
    # the hand (body surface + THROWER_HAND_M) at the shaft's back end, before the poke
    assert np.linalg.norm(back - t.xy_m) == pytest.approx(t.radius_m + THROWER_HAND_M)
    assert np.allclose(stick.closest_point(0.0, (*t.xy_m, stick.height_m))[:2], back)
    assert t.holds_id == 2


def test_the_thrower_never_moves_and_is_a_capsule_like_a_human(ball):
    t = Thrower.holding(ball, 2)
    for ts in TIMES_S:
        p, v = t.state(ts)
        np.testing.assert_array_equal(p, [*t.xy_m, 0.9])
        np.testing.assert_array_equal(v, 0.0)
    # closest point on its axis, z clamped to [r, h − r]; surface distance = ‖Δ‖ − r
    x, y = t.xy_m
    for z, zc in ((-1.0, 0.25), (0.3, 0.3), (1.2, 1.2), (3.0, 1.45)):
        np.testing.assert_allclose(t.closest_point(2.0, (x + 2.0, y, z)), [x, y, zc])
    assert t.surface_distance_m(0.0, (x + 2.0, y, 1.0)) == pytest.approx(1.75)
    assert t.surface_distance_m(0.0, (x, y, 2.7)) == pytest.approx(2.7 - 1.45 - 0.25)


def test_to_json_has_holds_id(ball):
    row = Thrower.holding(ball, 4).to_json()
    assert row["holds_id"] == 1 and row["id"] == 4 and row["role"] == "distractor"
    json.dumps(row)


def test_release_s_is_the_start(ball, stick):
    assert ball.release_s == ball.start_s == 1.5
    assert stick.release_s == stick.start_s == 1.0


def test_the_ball_sits_at_the_hand_until_release_then_leaves_it(ball):
    t = Thrower.holding(ball, 2)
    before = [ts for ts in TIMES_S if ts <= ball.release_s]
    after = [ts for ts in TIMES_S if ts >= ball.release_s + 0.2]
    for ts in before:
        p = ball.state(ts)[0]
        assert math.hypot(p[0] - t.xy_m[0], p[1] - t.xy_m[1]) <= HELD_XY_M
        np.testing.assert_array_equal(p, ball.start_m)  # held still, as without a thrower
    for ts in after:
        p = ball.state(ts)[0]
        assert math.hypot(p[0] - t.xy_m[0], p[1] - t.xy_m[1]) > HELD_XY_M + 0.5


@pytest.mark.parametrize("bad, match", [
    (dict(holds_id=0), "holds_id"), (dict(holds_id=True), "holds_id"), (dict(holds_id=7), "itself"),
    (dict(xy_m=(1.0, math.nan)), "xy_m"), (dict(height_m=0.4), "twice radius_m"),
])
def test_bad_throwers_are_refused(bad, match):
    kw = dict(id=7, xy_m=(0.0, 0.0), yaw_rad=0.0, holds_id=1) | bad
    with pytest.raises(ValueError, match=match):
        Thrower(**kw)


def test_only_a_ball_or_a_stick_is_held():
    from aprebot_sim.actors.obstacles import Human

    h = Human(id=1, start_xy_m=(3.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0)
    with pytest.raises(TypeError, match="Ball or a Stick"):
        Thrower.holding(h, 2)


# ------------------------------------------------------------------------------ scenarios


@pytest.mark.parametrize("name", ["rear_ball", "stick_leg", "thrown_ball_any", "crowd", "bench_camera"])
def test_scenarios_give_every_ball_and_stick_its_thrower_after_the_entries(name):
    spec = load_scenario(name)
    n = len(spec.entries)
    for seed in range(5):
        trial = spec.sample(seed)
        held = [o for o in trial.obstacles[:n] if isinstance(o, (Ball, Stick))]
        throwers = trial.obstacles[n:]
        assert [o.id for o in trial.obstacles] == list(range(1, n + len(held) + 1))
        assert all(isinstance(t, Thrower) for t in throwers)
        assert [t.holds_id for t in throwers] == [o.id for o in held]
        for t, o in zip(throwers, held):
            assert trial.sampled[t.id] == {"holds_id": o.id}
            assert trial.sampled[o.id]["thrower"] is True
            np.testing.assert_allclose(t.xy_m, Thrower.holding(o, t.id).xy_m)
            if isinstance(o, Ball):
                p = o.state(0.0)[0]
                assert math.hypot(p[0] - t.xy_m[0], p[1] - t.xy_m[1]) <= HELD_XY_M
        rows = trial.to_json()["obstacles"]
        assert [r["params"].get("holds_id") for r in rows[n:]] == [o.id for o in held]
        json.dumps(trial.to_json())


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.stem)
def test_no_thrower_stands_on_the_robot_s_start_or_in_the_clutter(path):
    spec = load_scenario(path)
    for seed in range(20):
        trial = spec.sample(seed)
        rx, ry, _ = trial.robot_start
        boxes = [o for o in trial.obstacles if isinstance(o, Static)]
        for t in (o for o in trial.obstacles if isinstance(o, Thrower)):
            assert t.surface_distance_m(0.0, (rx, ry, 0.3)) >= CLUTTER_MIN_CLEARANCE_M
            for z in np.linspace(t.radius_m, t.height_m - t.radius_m, 7):
                for box in boxes:
                    assert box.surface_distance_m(0.0, (*t.xy_m, z)) > t.radius_m, (seed, box.id)


@pytest.mark.parametrize("name", ["rear_ball", "stick_leg", "thrown_ball_any"])
def test_throwers_leave_the_entries_and_their_draws_unchanged(tmp_path, name):
    """The same file with ``thrower: false`` gives the same entry for a seed: the thrower draws
    nothing and takes the id after every entry."""
    path = scenario_dir() / f"{name}.yaml"
    text = path.read_text()
    assert "thrower:" not in text
    off = tmp_path / f"{name}.yaml"
    off.write_text(text.rstrip("\n") + "\n    thrower: false\n")
    with_t, without = load_scenario(path), load_scenario(off)
    for seed in (0, 3, 11):
        a, b = with_t.sample(seed), without.sample(seed)
        assert [o.id for o in b.obstacles] == [1]
        assert not any(isinstance(o, Thrower) for o in b.obstacles)
        assert b.sampled[1]["thrower"] is False
        assert a.obstacles[0].to_json() == b.obstacles[0].to_json()
        assert a.robot_start == b.robot_start and a.direction == b.direction
        assert {k: v for k, v in a.sampled[1].items() if k != "thrower"} == \
            {k: v for k, v in b.sampled[1].items() if k != "thrower"}
        assert [type(o) for o in a.obstacles] == [type(a.obstacles[0]), Thrower]


def test_the_thrower_field_is_in_the_schema_and_checked(tmp_path):
    from aprebot_sim.scenarios.catalog import FIELDS, ScenarioError, schema_table

    for section in ("obstacles", "distractors"):
        for kind in ("ball", "stick"):
            p = FIELDS[(section, kind)]["thrower"]
            assert p.type is bool and p.default is True
        assert "thrower" not in FIELDS[(section, "human")]
    assert "thrower" in schema_table()
    bad = tmp_path / "bad.yaml"
    bad.write_text((scenario_dir() / "rear_ball.yaml").read_text().replace("name: rear_ball", "name: bad")
                   + "    thrower: maybe\n")
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.thrower: expected a boolean"):
        load_scenario(bad)


# ------------------------------------------------------------------------------ world


def test_a_world_with_a_thrower_steps_and_the_thrower_stands_still(cfg):
    pytest.importorskip("mujoco")
    from aprebot.core.frames import rig_from_config
    from aprebot_sim.world.scene import OBSTACLE_PREFIX, World, build_world

    trial = load_scenario("rear_ball").sample(2)
    thrower = next(o for o in trial.obstacles if isinstance(o, Thrower))
    ball = trial.obstacle(thrower.holds_id)
    model, obstacles = build_world(trial, rig_from_config(cfg))
    body = model.body(f"{OBSTACLE_PREFIX}{thrower.id}")
    assert model.body_mocapid[body.id] >= 0  # a mocap body like the walking people
    world = World(model, obstacles, substeps=4)
    world.reset(*trial.robot_start)
    p0 = world.data.xpos[body.id].copy()
    np.testing.assert_allclose(p0, thrower.state(0.0)[0], atol=1e-9)
    n = int(round((ball.release_s + 0.5) / world.dt_s))  # past the release
    for _ in range(n):
        world.step_tick()
        np.testing.assert_allclose(world.data.xpos[body.id], p0, atol=1e-12)
    row = obstacles.index(thrower)
    np.testing.assert_array_equal(world.obstacle_v[row], 0.0)
    ball_row = obstacles.index(ball)
    assert np.linalg.norm(world.obstacle_v[ball_row]) > 1.0  # the ball has left the hand
    assert np.all(np.isfinite(world.data.qpos))
