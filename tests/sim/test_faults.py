"""Sensor faults in the simulator's sensor path (aprebot_sim.sensors.faults, SimRobot ``faults=``): strict
parsing of ``--faults``; per trial reproducible draws, one stream per fault; the blackout timed on
the primary's approach; and each fault seen on what SimRobot hands the controller, against a
fault-free run of the same trial (the controller is not in the loop, so physics and the sensors'
own noise are identical between the runs)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest

from aprebot.cli.main import main
from aprebot.core.frames import LidarFrame, Odometry, VelocityCommand
from aprebot_sim.backend import SimRobot
from aprebot_sim.sensors.faults import FAULT_KEYS, NOISE_ATTRS, FaultInjector, FaultSpec, FaultSpecError, blackout_window_s
from aprebot_sim.actors.obstacles import Human, Static

DT = 0.02  # s, the control tick


def walker() -> Human:
    """A person walking at the robot's start from 4 m ahead at 2 m/s from t = 0.2 s: aim at 2.4 s."""
    return Human(id=1, start_xy_m=(4.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=2.0, start_s=0.2,
                 radius_m=0.25, height_m=1.7)


# ------------------------------------------------------------------------------------- parsing

BAD_SPECS = [
    ("bogus=1", ["bogus", "known:", "lidar_drop"]),
    ("lidar_drop", ["lidar_drop", "needs a value", "0 <= lidar_drop < 1"]),
    ("camera_drop=", ["camera_drop", "needs a value"]),
    ("latency_s=0.1,latency_s=0.2", ["latency_s", "twice"]),
    ("noise_scale=two", ["noise_scale='two'", "not a number", "0 <= noise_scale <= 20"]),
    ("latency_s=nan", ["latency_s=nan", "not a finite number"]),
    ("odom_drift_m_s=inf", ["odom_drift_m_s=inf", "not a finite number"]),
    ("lidar_drop=1", ["lidar_drop=1", "out of range", "0 <= lidar_drop < 1"]),
    ("camera_drop=-0.1", ["camera_drop=-0.1", "out of range"]),
    ("latency_s=1.5", ["latency_s=1.5", "0 <= latency_s <= 1"]),
    ("noise_scale=21", ["noise_scale=21", "0 <= noise_scale <= 20"]),
    ("odom_drift_m_s=2", ["odom_drift_m_s=2", "0 <= odom_drift_m_s <= 1"]),
    ("camera_blackout_s=61", ["camera_blackout_s=61", "0 <= camera_blackout_s <= 60"]),
    ("lidar_drop=0.2,,camera_drop=0.1", ["empty entry"]),
]


@pytest.mark.parametrize("spec,fragments", BAD_SPECS, ids=[s for s, _ in BAD_SPECS])
def test_a_bad_spec_is_one_line_naming_the_key_value_and_range(spec, fragments):
    with pytest.raises(FaultSpecError) as err:
        FaultSpec.parse(spec)
    message = str(err.value)
    assert "\n" not in message and message.startswith("--faults:")
    for f in fragments:
        assert f in message, message


def test_empty_spec_is_no_fault_and_the_text_is_canonical():
    for blank in ("", "  ", "noise_scale=1,lidar_drop=0"):
        spec = FaultSpec.parse(blank)
        assert not spec and spec.to_text() == "" and spec == FaultSpec()
    spec = FaultSpec.parse(" camera_blackout_s = 2 , lidar_drop=0.20,latency_s=1 ")
    assert spec.to_text() == "lidar_drop=0.2,latency_s=1,camera_blackout_s=2"  # field order, %g
    assert FaultSpec.parse(spec.to_text()) == spec
    assert spec.slug() == "lidar_drop0.2_latency_s1_camera_blackout_s2"
    assert set(spec.changed()) == {"lidar_drop", "latency_s", "camera_blackout_s"}
    assert FAULT_KEYS == ("lidar_drop", "camera_drop", "latency_s", "noise_scale", "odom_drift_m_s",
                          "camera_blackout_s")


def test_a_spec_built_directly_is_checked_too():
    with pytest.raises(FaultSpecError, match="lidar_drop=1.5 is out of range"):
        FaultSpec(lidar_drop=1.5)
    with pytest.raises(FaultSpecError, match="latency_s=True is not a number"):
        FaultSpec(latency_s=True)
    assert FaultSpec(noise_scale=0).noise_scale == 0.0  # noise-free sensors are allowed


@pytest.mark.parametrize("argv", [["eval", "--suite", "quick", "--trials", "1", "--faults", "bogus=1"],
                                  ["run", "--scenario", "front_human", "--no-plot", "--faults", "lidar_drop=1"]])
def test_cli_bad_faults_is_one_line_exit_2(argv, capsys, tmp_path):
    out_dir = tmp_path / "out"
    rc = main([*argv, "--out", str(out_dir)])
    out, err = capsys.readouterr()
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("--faults:"), err
    assert argv[-1].split("=")[0] in lines[0]
    assert "Traceback" not in err and out == ""
    assert not out_dir.exists()  # refused before anything was built


# --------------------------------------------------------------------- the injector, no physics


def _drop_pattern(make_trial, spec: str, seed: int, n: int = 200) -> list[bool]:
    inj = FaultInjector(FaultSpec.parse(spec), make_trial(walker()), seed=seed)
    return [inj.lidar_frames([k], k * 0.05) == [] for k in range(n)]


def test_faults_are_reproducible_per_seed_and_each_has_its_own_stream(make_trial):
    pattern = _drop_pattern(make_trial, "lidar_drop=0.5", seed=3)
    assert pattern == _drop_pattern(make_trial, "lidar_drop=0.5", seed=3)
    assert pattern != _drop_pattern(make_trial, "lidar_drop=0.5", seed=4)
    assert 60 < sum(pattern) < 140  # ~half of 200
    # other faults draw from their own streams: the LiDAR's losses do not move
    assert pattern == _drop_pattern(make_trial, "lidar_drop=0.5,camera_drop=0.3,odom_drift_m_s=0.1,camera_blackout_s=1",
                                    seed=3)
    a = FaultInjector(FaultSpec(odom_drift_m_s=0.1), make_trial(walker()), seed=3).drift_velocity_m_s
    b = FaultInjector(FaultSpec(odom_drift_m_s=0.1), make_trial(walker()), seed=3).drift_velocity_m_s
    c = FaultInjector(FaultSpec(odom_drift_m_s=0.1), make_trial(walker()), seed=5).drift_velocity_m_s
    np.testing.assert_array_equal(a, b)
    assert np.linalg.norm(a) == pytest.approx(0.1) and not np.allclose(a, c)


def test_no_fault_passes_everything_through(make_trial):
    inj = FaultInjector(None, make_trial(walker()), seed=0)
    frame, odom = object(), Odometry(0.5, np.ones(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))
    assert inj.lidar_frames([frame], 0.5) == [frame] and inj.rgbd(frame, 0.5) is frame and inj.odometry(odom, 0.5) is odom
    sensor = type("Sensor", (), {"range_noise_m": 0.02})()
    assert inj.scale_noise(sensor).range_noise_m == 0.02
    assert not any(inj.stats().values())


def test_blackout_covers_the_primary_approach(make_trial):
    rng = np.random.default_rng(0)
    trial = make_trial(walker())  # aims at 2.4 s
    assert blackout_window_s(trial, 0.5, rng) == pytest.approx((1.4, 1.9))  # 1.0 to 0.5 s before
    assert blackout_window_s(trial, 2.0, rng) == pytest.approx((0.0, 2.0))  # clamped at the start
    box = Static(id=1, center_m=(3.0, 0.0, 0.5), size_m=(0.5, 0.5, 1.0))
    starts = [FaultInjector(FaultSpec(camera_blackout_s=1.0), make_trial(box, duration_s=5.0), seed=s).blackout_s[0]
              for s in (1, 1, 2)]
    assert starts[0] == starts[1] != starts[2]  # no aim time: a start drawn per seed ...
    assert all(0.0 <= s <= 4.0 for s in starts)  # ... inside the trial


# ------------------------------------------------------------------------------ on the SimRobot


class Tick(NamedTuple):
    t_s: float
    odom: Odometry
    lidar: LidarFrame | None
    true_p: np.ndarray


def record(robot: SimRobot, n: int, *, lidar: bool = True) -> list[Tick]:
    """``n`` ticks of zero command: what the controller would read after each."""
    robot.enable_sensors(lidar=lidar, camera=False)
    out = []
    for _ in range(n):
        robot.send(VelocityCommand())
        robot.wait_tick()
        out.append(Tick(robot.now_s(), robot.odometry(), robot.lidar(), robot.true_base_position().copy()))
    return out


N_TICKS = 80  # 1.6 s: 32 LiDAR frames at 20 Hz (the scan clock starts with the sensors)


@pytest.fixture(scope="module")
def baseline(cfg, make_trial):
    """The fault-free run, and the unscaled noise σ of its sensors."""
    with SimRobot(make_trial(walker()), cfg) as robot:
        ticks = record(robot, N_TICKS)
        sigmas = {n: getattr(s, n) for s in (robot._odom_model, robot._lidar) for n in NOISE_ATTRS if hasattr(s, n)}
        assert not any(robot.fault_stats().values())
    return ticks, sigmas


@pytest.mark.integration
def test_lidar_drop_latency_and_odometry_drift_on_the_robots_outputs(cfg, baseline, make_trial):
    base, _ = baseline
    spec = FaultSpec.parse("lidar_drop=0.5,latency_s=0.1,odom_drift_m_s=0.5")
    with SimRobot(make_trial(walker()), cfg, faults=spec) as robot:
        ticks = record(robot, N_TICKS)
        stats = robot.fault_stats()
        drift_v = robot._faults.drift_velocity_m_s
    for a, b in zip(base, ticks):  # the same physics
        np.testing.assert_array_equal(a.true_p, b.true_p)

    # lidar_drop: a seeded subset of the fault-free frames (same stamps and points) is delivered ...
    sent = {round(k.lidar.t_s, 6): k for k in base if k.lidar is not None}
    got = [k for k in ticks if k.lidar is not None]
    in_flight = sum(k.t_s > base[-1].t_s - 0.1 + 1e-6 for k in sent.values())  # due after the run's end
    assert len(got) + stats["lidar_frames_dropped"] + in_flight == len(sent) == 32
    assert 0.25 * len(sent) < stats["lidar_frames_dropped"] < 0.75 * len(sent)
    for k in got:
        ref = sent[round(k.lidar.t_s, 6)]
        np.testing.assert_array_equal(k.lidar.points, ref.lidar.points)
        # ... latency_s: each 0.1 s after the fault-free run delivered it, with its own stamp
        assert k.t_s == pytest.approx(ref.t_s + 0.1, abs=1e-6)

    # latency_s on odometry: the first 0.1 s keep the start's sample, then it lags by 0.1 s
    by_stamp = {round(k.odom.t_s, 6): k.odom for k in base}
    for i, k in enumerate(ticks):
        assert k.odom.t_s == pytest.approx(0.0 if i < 4 else k.t_s - 0.1, abs=1e-6)
    # odom_drift_m_s: the position walks off at 0.5 m/s in one direction; the velocity does not
    lagged = [k.odom for k in ticks[5:]]
    offsets = np.array([o.p - by_stamp[round(o.t_s, 6)].p for o in lagged])
    stamps = np.array([o.t_s for o in lagged])
    np.testing.assert_allclose(offsets[:, :2], stamps[:, None] * drift_v[None, :], atol=1e-9)
    np.testing.assert_allclose(offsets[:, 2], 0.0, atol=1e-12)
    assert np.linalg.norm(offsets[-1, :2]) == pytest.approx(0.5 * 1.5, abs=1e-6)  # grows with time
    for o in lagged:
        ref = by_stamp[round(o.t_s, 6)]
        np.testing.assert_array_equal(o.v, ref.v)
        np.testing.assert_array_equal(o.q, ref.q)
    assert stats["odom_drift_m"] == pytest.approx(0.5 * ticks[-1].t_s, abs=1e-3)

    # the same seed and spec: the same faults
    with SimRobot(make_trial(walker()), cfg, faults=spec) as again:
        ticks2 = record(again, N_TICKS)
        assert again.fault_stats() == stats
    assert [k.lidar.t_s for k in ticks2 if k.lidar is not None] == [k.lidar.t_s for k in got]


def test_noise_scale_multiplies_every_sensor_noise(cfg, baseline, make_trial):
    base, sigmas = baseline
    n = 20
    with SimRobot(make_trial(walker()), cfg, faults=FaultSpec(noise_scale=3.0)) as robot:
        ticks = record(robot, n)
        scaled = {name: getattr(s, name) for s in (robot._odom_model, robot._lidar) for name in NOISE_ATTRS
                  if hasattr(s, name)}
    assert set(scaled) == {"pos_noise_m", "vel_noise_m_s", "yaw_noise_rad", "gyro_noise_rad_s", "range_noise_m"}
    for name, sigma in sigmas.items():
        assert sigma > 0 and scaled[name] == pytest.approx(3.0 * sigma)
    # the same draws, three times as large: the odometry error is exactly tripled
    err_base = np.array([k.odom.p - k.true_p for k in base[:n]])
    err = np.array([k.odom.p - k.true_p for k in ticks])
    np.testing.assert_allclose(err, 3.0 * err_base, rtol=1e-6, atol=1e-12)
    assert np.abs(err_base).max() > 1e-4


def camera_stamps(config, make_trial, spec: FaultSpec, n: int) -> tuple[np.ndarray, dict]:
    """Stamps (s) of the RGB-D frames the controller gets over ``n`` ticks, and the fault stats."""
    stamps = []
    with SimRobot(make_trial(walker()), config, faults=spec) as robot:
        robot.enable_sensors(lidar=False, camera=True)
        assert robot._camera.depth_noise_coeff == pytest.approx(spec.noise_scale * config.sim.depth_noise_coeff_1_m)
        for _ in range(n):
            robot.send(VelocityCommand())
            robot.wait_tick()
            f = robot.rgbd()
            if f is not None:
                stamps.append(f.t_s)
        return np.array(stamps), robot.fault_stats()


@pytest.mark.integration
def test_camera_blackout_covers_the_approach(gl, cfg, make_trial):
    """A 1 s blackout on a person aiming at 2.4 s: no frame produced in [0.4, 1.4) s reaches the
    controller, every other one does (and the depth noise is scaled by noise_scale)."""
    stamps, stats = camera_stamps(cfg, make_trial, FaultSpec(camera_blackout_s=1.0, noise_scale=2.0), 90)  # 1.8 s
    period = 1.0 / cfg.camera.rate_hz
    assert (stats["camera_blackout_start_s"], stats["camera_blackout_end_s"]) == pytest.approx((0.4, 1.4))
    inside = (stamps >= 0.4 - 1e-6) & (stamps < 1.4 - 1e-6)
    assert not inside.any()
    before, after = stamps[stamps < 0.4].max(), stamps[stamps >= 1.4].min()
    assert before > 0.4 - period - DT and after < 1.4 + period + DT  # the gap is the blackout, no more
    assert np.all(np.diff(stamps[stamps < 0.4]) < period + DT)  # frames at the camera's rate outside it
    assert stats["rgbd_frames_blacked_out"] == pytest.approx(1.0 * cfg.camera.rate_hz, abs=1)
    assert len(stamps) + stats["rgbd_frames_blacked_out"] == pytest.approx(1.8 * cfg.camera.rate_hz, abs=1)


@pytest.mark.integration
def test_camera_drop_loses_a_share_of_the_frames(gl, cfg, make_trial):
    stamps, stats = camera_stamps(cfg, make_trial, FaultSpec(camera_drop=0.5), 75)  # 1.5 s: ~22 frames
    produced = len(stamps) + stats["rgbd_frames_dropped"]
    assert produced == pytest.approx(1.5 * cfg.camera.rate_hz, abs=1)
    assert 0.2 * produced < stats["rgbd_frames_dropped"] < 0.8 * produced
    assert "camera_blackout_start_s" not in stats and stats["rgbd_frames_blacked_out"] == 0
