"""The 2-D detector runtime (aprebot.perception.camera.detector) on tiny synthetic YOLO-layout ONNX
models exported here with torch: letterbox and mapping back to the original image, both output
layouts, class names from metadata and the class map, NMS, score floor, box cap, and the errors
for a missing or corrupt model, a bad class map and a bad image. Also the mAP arithmetic of
aprebot.train.detector."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest

from aprebot.perception.camera.detector import (DetectorError, Detections, YoloOnnxDetector, build_detector,
                                         builtin_model_path, parse_class_map)

torch = pytest.importorskip("torch")
pytest.importorskip("onnx")

W_IN, H_IN = 320, 192


class WhiteBox(torch.nn.Module):
    """Finds the bright (> 0.5 in every channel) pixels of the input and reports their bounding
    box as YOLOv8 would: class 0 at 0.9, the same box 2 px to the right as class 0 at 0.7 (NMS
    drops it), the box as class 1 at 0.6 (another class: kept); two fixed boxes of class 2 at
    0.05 (under the score floor) and 0.3, then empty boxes. Without bright pixels only the fixed
    ones remain."""

    def __init__(self, transposed: bool = False, nc: int = 3):
        super().__init__()
        self.transposed, self.nc = transposed, nc

    def forward(self, x):
        mask = (x > 0.5).all(dim=1)[0]  # (H, W)
        H, W = mask.shape
        cols = torch.arange(W, dtype=torch.float32)
        rows = torch.arange(H, dtype=torch.float32)
        colmask, rowmask = mask.any(dim=0), mask.any(dim=1)
        x1 = torch.where(colmask, cols, torch.full_like(cols, 1e4)).min()
        x2 = torch.where(colmask, cols, torch.full_like(cols, -1e4)).max() + 1
        y1 = torch.where(rowmask, rows, torch.full_like(rows, 1e4)).min()
        y2 = torch.where(rowmask, rows, torch.full_like(rows, -1e4)).max() + 1
        found = mask.any().float()
        cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1), (y2 - y1)
        one = torch.ones(())

        def col(bcx, bcy, bw, bh, cls, score):
            scores = [torch.zeros(()) for _ in range(self.nc)]
            scores[cls] = score
            return torch.stack([bcx * one, bcy * one, bw * one, bh * one, *scores])

        out = torch.stack([
            col(cx, cy, w, h, 0, 0.9 * found), col(cx + 2, cy, w, h, 0, 0.7 * found), col(cx, cy, w, h, 1, 0.6 * found),
            col(torch.tensor(20.0), torch.tensor(20.0), torch.tensor(20.0), torch.tensor(20.0), 2, torch.tensor(0.05)),
            col(torch.tensor(120.0), torch.tensor(70.0), torch.tensor(40.0), torch.tensor(40.0), 2, torch.tensor(0.3)),
        ], dim=1)
        out = torch.cat([out, torch.zeros(4 + self.nc, 59)], dim=1)[None]  # (1, 4 + nc, 64): N > 4 + nc as in YOLO
        return out.transpose(1, 2) if self.transposed else out


class ManyBoxes(torch.nn.Module):
    """``n`` disjoint boxes of class 0 with scores 0.2 .. 0.99 (the input is not looked at)."""

    def __init__(self, n=40):
        super().__init__()
        k = torch.arange(n, dtype=torch.float32)
        boxes = torch.stack([10 + (k % 10) * 30, 10 + (k // 10) * 40, torch.full_like(k, 20), torch.full_like(k, 20)])
        self.register_buffer("out", torch.cat([boxes, torch.linspace(0.2, 0.99, n)[None]], 0)[None])

    def forward(self, x):
        return self.out + 0 * x.mean()


def _export(module, path, names=None, dynamic=False, shape=(H_IN, W_IN)):
    import onnx

    x = torch.zeros(1, 3, *shape)
    kw = {"dynamic_axes": {"images": {2: "h", 3: "w"}}} if dynamic else {}
    torch.onnx.export(module, x, str(path), input_names=["images"], output_names=["output0"], opset_version=17,
                      dynamo=False, **kw)
    if names is not None:
        m = onnx.load(str(path))
        m.metadata_props.add(key="names", value=str(names))
        onnx.save(m, str(path))
    return path


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("detectors")
    names = {0: "human", 1: "ball", 2: "stick"}
    return {
        "v8": _export(WhiteBox(), d / "v8.onnx", names),
        "transposed": _export(WhiteBox(transposed=True), d / "transposed.onnx", names),
        "plain": _export(WhiteBox(), d / "plain.onnx"),
        "coco": _export(WhiteBox(), d / "coco.onnx", {0: "person", 1: "sports ball", 2: "frisbee"}),
        "dynamic": _export(WhiteBox(), d / "dynamic.onnx", names, dynamic=True),
        "many": _export(ManyBoxes(), d / "many.onnx", {0: "ball"}),
        "dir": d,
    }


OURS = ["human:human", "ball:ball", "stick:stick"]


def _image(w, h, box):
    img = np.zeros((h, w, 3), np.uint8)
    x1, y1, x2, y2 = box
    img[y1:y2, x1:x2] = 255
    return img


@pytest.mark.parametrize("layout", ["v8", "transposed"])
@pytest.mark.parametrize("size, box", [((424, 240), (100, 60, 152, 95)), ((640, 480), (100, 60, 150, 95)),
                                       ((320, 192), (10, 20, 50, 41)), ((200, 400), (25, 300, 75, 375))])
def test_letterbox_maps_boxes_back_to_the_original_image(models, layout, size, box):
    det = YoloOnnxDetector(models[layout], OURS, score_min=0.1)
    assert det.input_wh == (W_IN, H_IN)
    d = det.detect(_image(*size, box))
    assert isinstance(d, Detections) and d.xyxy.dtype == np.float32 and d.score.dtype == np.float32
    assert d.class_id.dtype == np.int64
    assert d.label == ("human", "ball", "stick")  # 0.9, 0.6, 0.3: NMS dropped the shifted twin
    np.testing.assert_allclose(d.score, [0.9, 0.6, 0.3], atol=1e-6)
    np.testing.assert_allclose(d.xyxy[0], box, atol=1.0)  # within 1 px of the white box
    np.testing.assert_allclose(d.xyxy[1], box, atol=1.0)
    # the fixed box (100, 50, 140, 90) in input px, mapped back through the letterbox
    w, h = size
    r = min(W_IN / w, H_IN / h)
    left, top = round((W_IN - round(w * r)) / 2 - 0.1), round((H_IN - round(h * r)) / 2 - 0.1)
    expect = np.clip([(100 - left) / r, (50 - top) / r, (140 - left) / r, (90 - top) / r], 0, [w, h, w, h])
    np.testing.assert_allclose(d.xyxy[2], expect, atol=1e-3)


def test_boxes_are_clipped_to_the_image(models):
    det = YoloOnnxDetector(models["v8"], OURS)
    # the fixed box lies beyond this short, wide image's content: clipped into it
    d = det.detect(_image(1000, 100, (0, 0, 50, 100)))
    assert (d.xyxy[:, [0, 2]] >= 0).all() and (d.xyxy[:, [0, 2]] <= 1000).all()
    assert (d.xyxy[:, [1, 3]] >= 0).all() and (d.xyxy[:, [1, 3]] <= 100).all()


def test_class_map_by_name_by_index_and_coco_names(models):
    coco = YoloOnnxDetector(models["coco"], ["human:human", "ball:ball", "stick:stick", "person:human",
                                              "sports ball:ball"])
    assert coco.names == ("person", "sports ball", "frisbee")
    assert coco.labels == ("human", "ball")  # frisbee (class 2) is not mapped: dropped
    d = coco.detect(_image(424, 240, (100, 60, 150, 95)))
    assert d.label == ("human", "ball") and list(d.class_id) == [0, 1]

    plain = YoloOnnxDetector(models["plain"], ["0:human", "2:stick"])
    assert plain.names == ("0", "1", "2")  # no metadata: the indices
    d = plain.detect(_image(424, 240, (100, 60, 150, 95)))
    assert d.label == ("human", "stick") and list(d.class_id) == [0, 2]

    one_label = YoloOnnxDetector(models["v8"], ["human:obstacle", "stick:obstacle"])
    assert one_label.labels == ("obstacle",)
    d = one_label.detect(_image(424, 240, (100, 60, 150, 95)))
    assert d.label == ("obstacle", "obstacle")


def test_class_map_errors(models):
    with pytest.raises(DetectorError, match=r"matches none of the model's classes \(0:person, 1:sports ball, "
                                            r"2:frisbee\)"):
        YoloOnnxDetector(models["coco"], ["stick:stick"])
    with pytest.raises(DetectorError, match="'human' is not 'model class:label'"):
        YoloOnnxDetector(models["v8"], ["human"])
    with pytest.raises(DetectorError, match="empty class or label"):
        parse_class_map(["human:"], ["human"])
    lut, labels = parse_class_map(["7:x", "1:b"], ["a", "b"])  # 7: no such class, ignored
    assert list(lut) == [-1, 0] and labels == ("b",)


def test_score_floor_nms_and_box_cap(models):
    low = YoloOnnxDetector(models["v8"], OURS, score_min=0.01, nms_iou=0.99)
    d = low.detect(_image(424, 240, (100, 60, 150, 95)))
    # the 0.05 box passes a floor of 0.01; an IoU limit of 0.99 keeps the shifted twin (IoU ~0.92)
    np.testing.assert_allclose(d.score, [0.9, 0.7, 0.6, 0.3, 0.05], atol=1e-6)
    many = YoloOnnxDetector(models["many"], ["ball:ball"], score_min=0.5, max_detections=5)
    d = many.detect(_image(424, 240, (0, 0, 1, 1)))
    assert len(d) == 5 and (np.diff(d.score) <= 0).all() and d.score[0] == pytest.approx(0.99)
    assert YoloOnnxDetector(models["many"], ["ball:ball"], score_min=0.5, max_detections=50).detect(
        _image(424, 240, (0, 0, 1, 1))).score.min() >= 0.5


def test_dynamic_input_uses_640(models):
    det = YoloOnnxDetector(models["dynamic"], OURS)
    assert det.input_wh == (640, 640)
    d = det.detect(_image(424, 240, (100, 60, 152, 95)))
    np.testing.assert_allclose(d.xyxy[0], (100, 60, 152, 95), atol=1.0)


def test_black_image_and_bad_images(models):
    det = YoloOnnxDetector(models["v8"], OURS)
    d = det.detect(np.zeros((240, 424, 3), np.uint8))
    assert d.label == ("stick",)  # only the fixed 0.3 box: nothing bright to find
    for bad in (np.zeros((240, 424, 3), np.float32), np.zeros((240, 424), np.uint8),
                np.zeros((240, 424, 4), np.uint8), np.zeros((0, 424, 3), np.uint8), [[0, 0, 0]]):
        with pytest.raises(DetectorError, match=r"must be an \(H, W, 3\) uint8 RGB image"):
            det.detect(bad)
    assert len(Detections.empty()) == 0 and Detections.empty().xyxy.shape == (0, 4)


def test_missing_and_corrupt_model_files(models, tmp_path):
    missing = tmp_path / "nope.onnx"
    with pytest.raises(DetectorError, match=f"{missing}: no such detector model file"):
        YoloOnnxDetector(missing, OURS)
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"\x08\x07not an onnx model at all" * 10)
    with pytest.raises(DetectorError, match=f"{corrupt}: not a loadable ONNX model"):
        YoloOnnxDetector(corrupt, OURS)
    with pytest.raises(DetectorError, match="score_min"):
        YoloOnnxDetector(models["v8"], OURS, score_min=1.5)


def test_build_detector_from_config(models, monkeypatch, tmp_path):
    section = dict(model=str(models["coco"]), class_map=("person:human", "sports ball:ball"), score_min=0.2,
                   nms_iou=0.5, max_detections=7, threads=1)
    det = build_detector(types.SimpleNamespace(detector=types.SimpleNamespace(**section)))
    assert isinstance(det, YoloOnnxDetector) and det.labels == ("human", "ball") and det.max_detections == 7
    section["model"] = str(tmp_path / "missing.onnx")
    with pytest.raises(DetectorError, match="detector.model .*missing.onnx: no such file"):
        build_detector(types.SimpleNamespace(detector=types.SimpleNamespace(**section)))
    assert builtin_model_path().parts[-3:] == ("aprebot", "models", "detector.onnx")
    from aprebot.perception.camera import detector as mod

    monkeypatch.setattr(mod, "builtin_model_path", lambda: tmp_path / "models" / "detector.onnx")
    section["model"] = "builtin"
    with pytest.raises(DetectorError, match="builtin detector model is missing; `aprebot train detector` makes it"):
        build_detector(types.SimpleNamespace(detector=types.SimpleNamespace(**section)))


def test_build_detector_reads_the_config_section(models, cfg):
    from aprebot.config import load_config

    assert cfg.detector.model == "builtin"
    c = load_config(sets=[f"detector.model={models['v8']}", "detector.score_min=0.5"])
    det = build_detector(c)
    assert det.score_min == 0.5 and det.labels == ("human", "ball", "stick")


# -- mAP arithmetic -------------------------------------------------------------------------------


def _set(boxes, classes):
    from aprebot.train.detector import DetectionSet

    return DetectionSet([np.zeros((240, 424, 3), np.uint8)] * len(boxes),
                        [np.asarray(b, np.float32).reshape(-1, 4) for b in boxes],
                        [np.asarray(c, np.int64) for c in classes], ("human", "ball", "stick"), {})


def test_average_precision_counts_matches_duplicates_and_ignore_regions():
    from aprebot.train.detector import average_precision, score_detections

    assert average_precision(np.array([1.0, 1.0]), np.array([0.9, 0.8]), 2) == pytest.approx(1.0)
    assert average_precision(np.array([0.0, 1.0]), np.array([0.9, 0.8]), 1) == pytest.approx(0.5)
    assert math.isnan(average_precision(np.array([]), np.array([]), 0))
    data = _set([[[10, 10, 60, 110], [200, 50, 203, 60]], [[100, 100, 140, 140]]], [[0, 2], [1]])
    dets = [
        (np.array([[11, 10, 60, 108], [12, 12, 61, 110], [200, 49, 203, 61], [300, 10, 340, 50]], np.float32),
         np.array([0.9, 0.8, 0.7, 0.6], np.float32), ("human", "human", "stick", "stick")),
        (np.array([[100, 100, 139, 141]], np.float32), np.array([0.5], np.float32), ("ball",)),
    ]
    s = score_detections(dets, data)
    h, b, st = (s["per_class"][k] for k in ("human", "ball", "stick"))
    # human: one TP then a duplicate (FP) at a lower score: AP stays 1
    assert h["ap50"] == pytest.approx(1.0) and h["true_positives"] == 1 and h["detections"] == 2
    assert b["ap50"] == pytest.approx(1.0)
    # the 3×10 px stick is an ignore region: the detection on it counts for nothing, the other is
    # a false positive of a class without scored ground truth (no AP)
    assert st["ignored"] == 1 and st["ground_truth"] == 0 and st["ap50"] is None and st["detections"] == 1
    assert s["map50"] == pytest.approx(1.0)
    every = score_detections(dets, data, ignore_small=False)
    assert every["per_class"]["stick"]["ground_truth"] == 1 and every["per_class"]["stick"]["ap50"] == pytest.approx(1.0)
