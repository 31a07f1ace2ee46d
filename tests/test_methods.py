"""``--method``: the registry, which input each method reads, and the CLI's one-line refusals."""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.core.frames import LidarFrame, Odometry, rig_from_config
from aprebot.methods import (DEFAULT_METHOD, MethodError, available_methods, build_method, check_method,
                             method_perception)
from aprebot.methods.base import Action, LidarBaseline


def test_the_methods_of_table_one_are_registered():
    assert {"aprebot", "raycast", "fapp", "omni"} <= set(available_methods())
    assert DEFAULT_METHOD == "aprebot"
    with pytest.raises(MethodError, match="unknown method 'nope'; available: .*fapp"):
        check_method("nope")


def test_only_aprebot_takes_a_perception_mode():
    assert method_perception("aprebot", None) == "lidar+camera"
    assert method_perception("aprebot", "privileged") == "privileged"
    for name in ("raycast", "fapp", "omni"):
        assert method_perception(name, None) == "lidar-raw"
        assert method_perception(name, "lidar-raw") == "lidar-raw"
        with pytest.raises(MethodError, match=f"--method {name} reads lidar-raw only"):
            method_perception(name, "privileged")


def test_build_method_gives_aprebot_a_tree_and_its_mode(tmp_path, cfg):
    from aprebot.paths import default_tree_path

    source, controller = build_method("aprebot", cfg, rig_from_config(cfg), perception="lidar",
                                      tree=str(default_tree_path()))
    assert source.needs_lidar and not source.needs_camera
    assert hasattr(controller, "step") and controller is not source
    src, ctrl = build_method("raycast", cfg, rig_from_config(cfg))
    assert src is ctrl and not src.needs_camera


class _Still(LidarBaseline):
    name = "still_test"

    def decide(self, frame):
        return Action(np.array([3.0, 4.0]), evading=True, target_id=7, threat=0.5)


def _odom(t: float) -> Odometry:
    return Odometry(t, np.array([0.0, 0.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))


def test_the_baseline_base_cleans_frames_accumulates_and_clips(cfg):
    b = _Still(cfg, rig_from_config(cfg), max_speed_m_s=1.0)
    pts = np.array([[2.0, 0.0, 0.2], [np.nan, 0, 0], [0.05, 0.0, 0.0], [3.0, 0.0, -0.38]], dtype=np.float32)
    z = np.zeros(len(pts), dtype=np.float32)
    frame = b.update(0.05, _odom(0.05), LidarFrame(0.05, pts, z, z), None)
    assert b.new_cloud and len(b.cloud.points_w) == 1  # NaN, inside the blind zone, and the ground dropped
    assert b.cloud.points_w[0] == pytest.approx([2.0, 0.0, 0.6])  # base 0.3 m + mount 0.1 m
    b.update(0.10, _odom(0.10), LidarFrame(0.10, pts[:1] + 1, z[:1], z[:1]), None)
    assert len(b.cloud.points_w) == 2  # the previous 20 Hz frame joins (lidar_tracking.accumulate_s)
    b.update(0.20, _odom(0.20), LidarFrame(0.20, pts[:1], z[:1], z[:1]), None)
    assert len(b.cloud.points_w) == 1
    b.update(0.21, _odom(0.21), LidarFrame(0.15, pts[:1], z[:1], z[:1]), None)  # out of order
    assert not b.new_cloud and b.stats()["lidar_frames_skipped"] == 1
    d = b.step(frame)
    assert d.behaviour == "retreat" and d.target_id == 7
    assert np.hypot(*d.v_cmd) == pytest.approx(1.0)  # clipped to max_speed_m_s, direction kept
    assert d.v_cmd == pytest.approx([0.6, 0.8])


@pytest.mark.parametrize("argv, expected", [
    (["run", "--method", "nope"], "unknown method 'nope'"),
    (["run", "--method", "fapp", "--perception", "privileged"], "--method fapp reads lidar-raw only"),
    (["eval", "--suite", "quick", "--trials", "1", "--method", "raycast", "--perception", "lidar"],
     "--method raycast reads lidar-raw only"),
])
def test_cli_refuses_bad_methods_in_one_line(argv, expected, capsys, tmp_path):
    from aprebot.cli.main import main

    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0]
    assert not (tmp_path / "o").exists()
