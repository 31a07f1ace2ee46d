"""The simulated MID-360 at the driver's faster publish rates: points cast between control ticks
with their own stamps, every frame handed over (merged) once per tick, the same points per second."""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.frames import LidarFrame, VelocityCommand
from aprebot.core.transforms import Transform
from aprebot_sim.backend import SimRobot
from aprebot_sim.actors.obstacles import Ball


def test_merge_keeps_every_point_at_its_own_time():
    a = LidarFrame(1.00, np.ones((3, 3), np.float32), np.array([0.0, 0.004, 0.009], np.float32),
                   np.full(3, 10.0, np.float32))
    b = LidarFrame(1.01, 2 * np.ones((2, 3), np.float32), np.array([0.0, 0.008], np.float32),
                   np.full(2, 20.0, np.float32))
    m = LidarFrame.merge([b, a])  # order does not matter
    assert m.t_s == 1.00 and len(m) == 5
    np.testing.assert_allclose(m.t_s + m.t_offset_s, [1.0, 1.004, 1.009, 1.01, 1.018], atol=1e-6)
    np.testing.assert_array_equal(m.intensity, [10, 10, 10, 20, 20])
    assert LidarFrame.merge([]) is None and LidarFrame.merge([a]) is a


@pytest.mark.parametrize("rate_hz", [20.0, 50.0, 100.0])
def test_a_fast_rate_gives_the_same_points_per_second_each_stamped_between_ticks(rate_hz, make_trial):
    per_frame = int(200000 / rate_hz)
    config = load_config(sets=[f"lidar.rate_hz={rate_hz:g}", f"lidar.points_per_frame={per_frame}"])
    ball = Ball(id=1, start_m=(3.0, 0.0, 1.0), aim_m=(0.0, 0.0, 0.3), speed_m_s=3.0, start_s=1e3)
    with SimRobot(make_trial(ball), config) as robot:
        robot.enable_sensors(lidar=True, camera=False)
        stamps, n_frames = [], 0
        for _ in range(25):  # 0.5 s
            robot.send(VelocityCommand())
            robot.wait_tick()
            f = robot.lidar()
            if f is not None:
                n_frames += 1
                if not len(f):  # that part of the sweep saw only sky
                    continue
                stamps.append(f.t_s + f.t_offset_s.astype(float))
                assert f.t_s + float(f.t_offset_s.max()) <= robot.now_s() + 1e-6  # no point from the future
        t = np.concatenate(stamps)
    # one merged frame per tick at 50 and 100 Hz; the rays at 200k/s less the misses (sky)
    assert n_frames >= (24 if rate_hz >= 50 else 9)
    # stamps are resolved at the physics substep (2.5 ms), not the control tick (20 ms); parts of
    # the elevation sweep see only sky in this empty scene, so some stretches hold no point
    steps = np.diff(np.unique(np.round(t, 5)))
    assert steps.min() == pytest.approx(0.0025, abs=2e-5)
    assert np.mean(np.abs(steps - 0.0025) < 2e-5) > 0.6


def test_a_fast_ball_is_seen_where_it_was_at_each_points_own_time(make_trial):
    config = load_config(sets=["lidar.rate_hz=50", "lidar.points_per_frame=4000"])
    ball = Ball(id=1, start_m=(2.5, 1.5, 0.9), aim_m=(2.5, -3.0, 0.9), speed_m_s=8.0, start_s=0.05)
    with SimRobot(make_trial(ball), config) as robot:
        robot.enable_sensors(lidar=True, camera=False)
        errors = []
        for _ in range(30):
            robot.send(VelocityCommand())
            robot.wait_tick()
            f = robot.lidar()
            if f is None or not len(f):
                continue
            d = robot.world.data
            wfl = Transform.from_pose(robot.go2.base_position(d), robot.go2.base_quat(d)).compose(
                robot.rig.body_from_lidar)  # the robot stands: its pose now is its pose then
            pts = wfl.apply(f.points.astype(float))
            times = f.t_s + f.t_offset_s.astype(float)
            centres = np.array([ball.state(t)[0] for t in times])
            dist = np.linalg.norm(pts - centres, axis=1)
            on_ball = dist < 0.3
            errors.extend(np.abs(dist[on_ball] - ball.radius_m))
    # the ball moves 2 cm per substep and 16 cm per control tick: at each point's own time its
    # surface lies within the range noise (σ 2 cm) plus a substep's travel
    assert len(errors) > 20
    assert np.median(errors) < 0.03 and np.percentile(errors, 95) < 0.07
