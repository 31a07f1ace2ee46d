"""Detector training data rendered in the simulator (aprebot_sim.detector_data): labels are the boxes of
the visible pixels (projection, occlusion, truncation, out of view), sets are seeded and reused;
`aprebot train detector` end to end on a tiny set; and the committed builtin model finds a
rendered person and ball."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot.core.frames import rig_from_config

from aprebot.core.transforms import Transform

BALL = 1  # class index of 'ball' (aprebot_sim.detector_data.CLASSES)


@pytest.fixture(scope="module")
def renderer(cfg, gl):
    from aprebot_sim.detector_data import SceneRenderer

    r = SceneRenderer(rig_from_config(cfg), seed=0)
    yield r
    r.close()


def _projected_box(renderer, scene, center, radius):
    """Edge-convention box of a sphere's projection (pixel i spans [i, i + 1))."""
    rng = np.random.default_rng(0)
    v = rng.normal(size=(20000, 3))
    pts = np.asarray(center) + radius * v / np.linalg.norm(v, axis=1, keepdims=True)
    world_from_cam = Transform.from_pose(scene.base_pos, scene.base_quat).compose(renderer.rig.body_from_camera)
    uv = renderer.camera(scene.big).intrinsics.project(world_from_cam.inverse().apply(pts))
    # OpenCV pixel centres are at integers: the edge of pixel i is at i − 0.5
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()]) + 0.5


@pytest.mark.parametrize("big", [False, True])
def test_a_ball_in_view_gets_the_box_of_its_projection(renderer, big):
    from aprebot_sim.detector_data import CLASSES, Placed, Scene

    center, radius = (3.0, 0.6, 0.5), 0.11
    scene = Scene(objects=(Placed.ball(center, radius, distance_m=2.8),), big=big)
    rgb, labels = renderer.render(scene)
    assert rgb.shape == ((480, 640, 3) if big else (240, 424, 3)) and rgb.dtype == np.uint8
    assert len(labels) == 1
    c, box, pixels, dist = labels[0]
    assert CLASSES[c] == "ball" and dist == pytest.approx(2.8)
    np.testing.assert_allclose(box, _projected_box(renderer, scene, center, radius), atol=1.5)
    w, h = box[2] - box[0], box[3] - box[1]
    assert pixels == pytest.approx(math.pi * w * h / 4, rel=0.15)  # a disc fills π/4 of its box


def test_occluded_truncated_and_out_of_view_objects(renderer):
    from aprebot_sim.detector_data import Placed, Scene

    ball = Placed.ball((4.0, 0.0, 0.37), 0.15)
    _, free = renderer.render(Scene(objects=(ball,)))
    full = np.array(free[0][1])
    # a wall between covers the ball completely: no label (and the wall has none)
    _, labels = renderer.render(Scene(objects=(ball, Placed.box((2.0, 0.0), (0.1, 1.2, 1.5)))))
    assert labels == []
    # a wall covering y >= 0 (the image's left half from here) hides the ball's left half
    _, labels = renderer.render(Scene(objects=(ball, Placed.box((2.0, 0.5), (0.1, 1.0, 1.5)))))
    assert len(labels) == 1
    half = np.array(labels[0][1])
    assert half[2] == pytest.approx(full[2], abs=1) and half[1] == pytest.approx(full[1], abs=1)
    assert half[3] == pytest.approx(full[3], abs=1)
    assert (half[2] - half[0]) == pytest.approx((full[2] - full[0]) / 2, abs=2)
    # behind the robot, or far outside the field of view: nothing
    _, labels = renderer.render(Scene(objects=(Placed.ball((-3.0, 0.0, 0.3)), Placed.ball((1.0, 2.5, 0.3)))))
    assert labels == []
    # across the left image border: a box cut at x = 0, narrower than the whole ball's
    scene = Scene(objects=(Placed.ball((2.3, 1.3, 0.37), 0.11),))
    _, labels = renderer.render(scene)
    assert len(labels) == 1
    box = np.array(labels[0][1])
    whole = _projected_box(renderer, scene, (2.3, 1.3, 0.37), 0.11)
    assert box[0] == 0 and whole[0] < -2 and box[2] == pytest.approx(whole[2], abs=1.5)


def test_sets_are_seeded_sized_and_reused(renderer, tmp_path):
    from aprebot.train.detector import load_dataset
    from aprebot_sim.detector_data import render_dataset

    assert renderer.draw(3, 1, False) == renderer.draw(3, 1, False)
    assert renderer.draw(3, 1, False) != renderer.draw(3, 0, False)
    rig = renderer.rig
    first = render_dataset(tmp_path / "val", 5, rig=rig, seed=0, split=1, shard_images=1)
    assert first["rendered"] == 5
    again = render_dataset(tmp_path / "val", 5, rig=rig, seed=0, split=1, shard_images=1)
    assert again["rendered"] == 0 and again["reused"] == 5
    data = load_dataset(tmp_path / "val", 5)
    assert data.class_names == ("human", "ball", "stick")
    # every fifth shard is 640×480 at the same horizontal field of view
    assert [im.shape[:2] for im in data.images] == [(240, 424)] * 4 + [(480, 640)]
    rgb, labels = renderer.sample(2, 1, False)
    np.testing.assert_array_equal(rgb, data.images[2])
    np.testing.assert_allclose(np.array([b for _, b, _, _ in labels]).reshape(-1, 4), data.boxes[2])
    other_seed = render_dataset(tmp_path / "val", 2, rig=rig, seed=5, split=1, shard_images=1)
    assert other_seed["rendered"] == 2 and len(list((tmp_path / "val").glob("shard-*.npz"))) == 2


def test_train_detector_end_to_end_on_a_tiny_set(tmp_path, capsys):
    from aprebot.cli.main import main
    from aprebot.perception.camera.detector import YoloOnnxDetector

    out = tmp_path / "tiny.onnx"
    args = ["train", "detector", "--images", "16", "--val-images", "8", "--epochs", "1", "--data",
            str(tmp_path / "data"), "--out", str(out), "--workers", "1", "--seed", "2"]
    assert main(args + ["--json"]) == 0
    card = json.loads(capsys.readouterr().out)
    assert card["command"] == "aprebot train detector --images 16 --val-images 8 --epochs 1 --seed 2"
    assert card["train_images"] == 16 and card["val_images"] == 8 and card["seed"] == 2
    assert set(card["ap50"]) == {"human", "ball", "stick"} and "map50" in card
    assert set(card["latency_one_core"]) == {"424x240", "640x480"}
    assert card["file_bytes"] == out.stat().st_size < 4_000_000
    assert json.loads((tmp_path / "tiny.json").read_text())["parameters"] == card["parameters"]
    det = YoloOnnxDetector(out, ["human:human", "ball:ball", "stick:stick"])
    assert det.names == ("human", "ball", "stick") and det.input_wh == tuple(card["input_wh"])
    assert det.metadata["aprebot_seed"] == "2" and det.metadata["aprebot_command"] == card["command"]
    det.detect(np.zeros((240, 424, 3), np.uint8))
    # re-scoring reuses the renders; --model without --eval-only is refused
    assert main(["train", "detector", "--eval-only", "--model", str(out), "--val-images", "8", "--seed", "2",
                 "--data", str(tmp_path / "data"), "--workers", "1"]) == 0
    text = capsys.readouterr()
    assert "mAP@0.5" in text.out and "rendering" not in text.err
    assert main(["train", "detector", "--model", str(out)]) == 2
    assert "--model goes with --eval-only" in capsys.readouterr().err
    assert main(["train", "detector", "--eval-only", "--model", str(tmp_path / "none.onnx"), "--data",
                 str(tmp_path / "data"), "--val-images", "8", "--seed", "2", "--workers", "1"]) == 2
    assert "none.onnx: no such detector model file" in capsys.readouterr().err


def test_the_builtin_model_finds_a_rendered_person_and_ball(renderer, cfg):
    from aprebot.core.geometry import iou_xyxy
    from aprebot.perception.camera.detector import build_detector
    from aprebot_sim.detector_data import CLASSES, Placed, Scene

    det = build_detector(cfg)  # the committed aprebot/models/detector.onnx
    for big in (False, True):
        scene = Scene(objects=(Placed.human((3.5, -0.7)), Placed.ball((2.5, 0.6, 0.4), 0.11)), big=big)
        rgb, labels = renderer.render(scene)
        assert sorted(CLASSES[c] for c, *_ in labels) == ["ball", "human"]
        found = det.detect(rgb)
        for c, box, _, _ in labels:
            name = CLASSES[c]
            mine = np.array([lab == name for lab in found.label], dtype=bool)
            assert mine.any(), f"no {name} found ({found})"
            iou = iou_xyxy(np.array([box]), found.xyxy[mine])[0]
            k = int(np.argmax(iou))
            assert iou[k] >= 0.5 and found.score[mine][k] > 0.5, (name, box, found)
