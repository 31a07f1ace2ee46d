"""``aprebot bench perception``: a tiny run (one scene, a few frames) gives the JSON the command
promises. No timing thresholds: the figures depend on the machine."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from aprebot.perception.camera.pipeline import CAMERA_STAGES
from aprebot.perception.lidar.pipeline import STAGES

REPO = Path(__file__).resolve().parents[1]
BLOCK_KEYS = ("frames", "median_ms", "p95_ms", "max_ms", "stages_median_ms", "points_in_median",
              "points_roi_median", "voxels_median", "clusters_median")


def test_bench_perception_json_on_a_tiny_run():
    # in a subprocess: the bench pins its process (every thread of it) to one core
    proc = subprocess.run([sys.executable, "-m", "aprebot.cli.main", "bench", "perception", "--scenario", "clutter_walk",
                           "--frames", "3", "--warmup", "1", "--json"],
                          cwd=REPO, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    for key in ("lidar_median_ms", "lidar_p95_ms", "stages_median_ms", "headline_scene", "scenes", "overall",
                "targets"):
        assert key in res, key
    assert res["headline_scene"] == "clutter_walk" and list(res["scenes"]) == ["clutter_walk"]
    assert res["lidar_median_ms"] >= 0 and res["lidar_p95_ms"] >= res["lidar_median_ms"]
    assert set(res["stages_median_ms"]) == set(STAGES)
    assert all(v >= 0 for v in res["stages_median_ms"].values())
    scene = res["scenes"]["clutter_walk"]
    for key in BLOCK_KEYS:
        assert key in scene, key
    assert scene["frames"] == 3 and scene["frames_warmup"] == 1 and scene["frames_recorded"] == 4
    assert all(v >= 0 for v in scene["stages_median_ms"].values())
    assert scene["points_in_median"] > 0 and scene["points_in_median"] >= scene["points_roi_median"] >= 0
    # the camera pathway on bench_camera's 640x480 frames: people and a ball in view
    cam = res["camera"]
    assert res["camera_median_ms"] == cam["camera_median_ms"] > 0
    assert cam["image_px"] == [640, 480] and cam["frames"] == 3 and cam["scene"] == "bench_camera"
    assert set(cam["stages_median_ms"]) == set(CAMERA_STAGES)
    assert cam["frames_with_detections"] == 3 and cam["detections_median"] >= 2


def test_bench_perception_bad_frames_is_exit_2():
    proc = subprocess.run([sys.executable, "-m", "aprebot.cli.main", "bench", "perception", "--frames", "0"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--frames" in proc.stderr
