"""Detector training data rendered in the simulator (aprebot_sim.tools.detector_data): labels are the boxes of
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

BALL = 1  # class index of 'ball' (aprebot_sim.tools.detector_data.CLASSES)


@pytest.fixture(scope="module")
def renderer(cfg, gl):
    from aprebot_sim.tools.detector_data import SceneRenderer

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
    from aprebot_sim.tools.detector_data import CLASSES, Placed, Scene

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
    from aprebot_sim.tools.detector_data import Placed, Scene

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


def _weighted_cov(img: np.ndarray, background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre (2,) and covariance (2, 2) px² (u right, v down) of the pixels weighted by how much
    they differ from ``background``."""
    w = np.abs(img.astype(float) - background.astype(float)).sum(axis=-1)
    w[w < 6.0] = 0.0
    v, u = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    uv = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)
    w = w.ravel() / w.sum()
    c = w @ uv
    d = uv - c
    return c, (d * w[:, None]).T @ d


def test_a_moving_ball_is_smeared_along_its_image_velocity_and_a_still_one_is_not(renderer):
    from aprebot_sim.tools.detector_data import Placed, Scene

    T = 0.02  # s of exposure
    centre, radius = (3.0, 0.3, 0.45), 0.11
    wall = Placed.box((5.0, 0.0), (0.2, 6.0, 3.0), rgba=(0.5, 0.5, 0.5, 1.0))  # a plain background
    red = (0.9, 0.1, 0.1, 1.0)
    background, _ = renderer.render(Scene(objects=(wall,), exposure_s=T))
    still = Scene(objects=(Placed.ball(centre, radius, red), wall), exposure_s=T)
    img_still, lab_still = renderer.render(still)
    # nothing moves: one render, the same image as with no exposure at all
    assert renderer.exposure_offsets(still) == [0.0]
    np.testing.assert_array_equal(img_still, renderer.render(Scene(objects=still.objects))[0])
    # moving right and up across the image (the camera looks along +x: −y is right, +z up)
    ball = Placed.ball(centre, radius, red, velocity=(0.0, -5.0, 3.0))
    moving = Scene(objects=(ball, wall), exposure_s=T)
    w = renderer.image_velocity(moving, ball)  # px/s
    assert w[0] > 0 and w[1] < 0
    offsets = renderer.exposure_offsets(moving)
    length = float(np.linalg.norm(w)) * T  # px swept over the exposure
    assert 8 < length < 16 and len(offsets) >= length / 1.5 and max(offsets) - min(offsets) < T
    img, labels = renderer.render(moving)
    c0, cov_still = _weighted_cov(img_still, background)
    c1, cov_moving = _weighted_cov(img, background)
    assert np.linalg.norm(c1 - c0) < 1.0  # the smear is centred on the ball at mid-exposure
    evals, evecs = np.linalg.eigh(cov_moving - cov_still)  # what the motion added
    along = evecs[:, -1]
    assert abs(along @ w) / np.linalg.norm(w) > 0.97  # along the image velocity
    # a uniform smear of length L adds L²/12 along it, the edge samples a little less; nothing across it
    assert evals[-1] == pytest.approx(length ** 2 / 12, rel=0.3)
    assert abs(evals[0]) < 0.15 * evals[-1]
    # the still ball's spread is round; the moving one's is stretched along its motion
    e_still = np.linalg.eigvalsh(cov_still)
    assert e_still[1] / e_still[0] < 1.1
    # its label spans the smear: wider and taller than the still ball's box by the sweep
    (_, box, _, _), (_, box_still, _, _) = labels[0], lab_still[0]
    sweep = np.abs(w) * T * (len(offsets) - 1) / len(offsets)
    assert (box[2] - box[0]) - (box_still[2] - box_still[0]) == pytest.approx(sweep[0], abs=2.0)
    assert (box[3] - box[1]) - (box_still[3] - box_still[1]) == pytest.approx(sweep[1], abs=2.0)
    # part-covered pixels: the background shows through the smear's ends
    def partly(im):
        diff = np.abs(im.astype(float) - background).sum(axis=-1)
        frac = diff / diff.max()
        return np.count_nonzero((frac > 0.15) & (frac < 0.7))

    assert partly(img) > 3 * partly(img_still)


@pytest.mark.integration
def test_flight_scenes_are_seeded_fast_and_apart_from_the_default_stream(renderer, tmp_path):
    from aprebot_sim.tools.detector_data import EXPOSURE_S, render_dataset

    scenes = [renderer.draw(i, 1, False, "flight") for i in range(40)]
    assert scenes[3] == renderer.draw(3, 1, False, "flight") and scenes[3] != renderer.draw(3, 1, False)
    assert all(EXPOSURE_S[0] <= s.exposure_s <= EXPOSURE_S[1] for s in scenes)
    balls = [o for s in scenes for o in s.objects if o.kind == "ball"]
    speeds = np.array([np.linalg.norm(o.velocity) for o in balls])
    assert len(balls) >= 40 and speeds.min() >= 3.0 and speeds.max() <= 8.0
    far = [o.distance_m for o in balls if 2.0 <= o.distance_m <= 7.0]
    assert len(far) > 0.6 * len(balls)  # most are small and far
    assert all(o.kind == "static" or o.kind == "human" or any(o.velocity) for s in scenes for o in s.objects)
    default = renderer.draw(3, 1, False)
    assert default.exposure_s == 0.0 and not any(any(o.velocity) for o in default.objects)
    info = render_dataset(tmp_path / "flight", 2, rig=renderer.rig, seed=0, split=1, shard_images=1, variant="flight")
    assert info["meta"]["variant"] == "flight" and info["rendered"] == 2
    with pytest.raises(ValueError, match="unknown scene variant"):
        renderer.draw(0, 1, False, "blur")


@pytest.mark.integration
def test_sets_are_seeded_sized_and_reused(renderer, tmp_path):
    from aprebot.train.detector import load_dataset
    from aprebot_sim.tools.detector_data import render_dataset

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


@pytest.mark.integration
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
    from aprebot_sim.tools.detector_data import CLASSES, Placed, Scene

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
