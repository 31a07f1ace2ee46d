"""Fine-tuning the detector: a network started from the shipped ONNX export computes what the
export does, a run interrupted after a checkpoint resumes to the same weights, the recall count,
and the rule that decides whether a fine-tuned model replaces the shipped one."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnx")


@pytest.fixture(scope="module")
def builtin():
    from aprebot.perception.camera.detector import builtin_model_path

    return builtin_model_path()


@pytest.mark.integration
def test_a_network_started_from_the_onnx_export_computes_what_it_does(builtin):
    import onnxruntime as ort
    import torch

    from aprebot.train.detector.init import init_from, onnx_architecture

    arch = onnx_architecture(builtin)
    assert arch["classes"] == ("human", "ball", "stick")
    model, folded = init_from(builtin, len(arch.pop("classes")), **arch)
    assert folded
    model.eval()
    model.export = True
    x = np.random.default_rng(0).random((1, 3, 224, 384), dtype=np.float32)
    with torch.no_grad():
        mine = model(torch.from_numpy(x)).numpy()
    theirs = ort.InferenceSession(str(builtin), providers=["CPUExecutionProvider"]).run(None, {"images": x})[0]
    assert mine.shape == theirs.shape and np.abs(mine - theirs).max() < 1e-2  # px and scores, float32


def _tiny_set():
    from aprebot.train.detector.data import DetectionSet

    rng = np.random.default_rng(0)
    images, boxes, classes = [], [], []
    for i in range(8):
        img = rng.integers(0, 60, (240, 424, 3), dtype=np.uint8)
        x, y = 40 + 30 * i, 80
        img[y:y + 40, x:x + 40] = (220, 60, 40)
        images.append(img)
        boxes.append(np.array([[x, y, x + 40, y + 40]], np.float32))
        classes.append(np.array([1]))
    return DetectionSet(images, boxes, classes, ("human", "ball", "stick"), {})


@pytest.mark.integration
def test_an_interrupted_fine_tune_resumes_from_its_checkpoint_to_the_same_weights(builtin, tmp_path, monkeypatch):
    import torch

    import aprebot.train.detector.loop as loop
    from aprebot.train.detector.init import onnx_architecture
    from aprebot.train.settings import DetectorTrainSettings

    arch = onnx_architecture(builtin)
    arch.pop("classes")
    data = _tiny_set()

    def settings(ck):
        return DetectorTrainSettings(epochs=2, batch=4, lr=1e-4, warmup_iters=1, threads=1, bf16=False,
                                     init=str(builtin), checkpoint=str(ck) if ck else "", checkpoint_every=1, **arch)

    whole, info = loop.train_model(data, settings(None))
    assert info["batchnorm_frozen"] and info["iterations"] == 4
    saved = []
    real = loop.save_checkpoint

    def save_then_stop(*args, **kwargs):
        real(*args, **kwargs)
        saved.append(1)
        if len(saved) == 3:
            raise KeyboardInterrupt  # the machine went away after the third iteration

    monkeypatch.setattr(loop, "save_checkpoint", save_then_stop)
    ck = tmp_path / "ck.pt"
    with pytest.raises(KeyboardInterrupt):
        loop.train_model(data, settings(ck))
    monkeypatch.setattr(loop, "save_checkpoint", real)
    lines = []
    resumed, _ = loop.train_model(data, settings(ck), lines.append)
    assert any("resuming" in line and "iteration 3 of 4" in line for line in lines)
    a, b = whole.state_dict(), resumed.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.allclose(a[k].float(), b[k].float(), atol=1e-6), k


def test_recall_counts_boxes_found_above_the_score():
    from aprebot.train.detector.data import DetectionSet
    from aprebot.train.detector.score import recall_at

    data = DetectionSet([np.zeros((240, 424, 3), np.uint8)] * 2,
                        [np.array([[10, 10, 40, 40], [100, 100, 130, 130]], np.float32), np.array([[0, 0, 2, 2]], np.float32)],
                        [np.array([1, 1]), np.array([1])], ("human", "ball", "stick"), {})
    dets = [(np.array([[11, 10, 40, 41], [100, 100, 130, 130]], np.float32), np.array([0.9, 0.3]), ("ball", "ball")),
            (np.zeros((0, 4)), np.zeros(0), ())]
    r = recall_at(dets, data, score_min=0.5)
    assert r == {"human": None, "ball": 0.5, "stick": None}  # the 2 px box is an ignore region
    assert recall_at(dets, data, score_min=0.2)["ball"] == 1.0


def test_the_ship_rule():
    from aprebot.train.detector.finetune import MAX_DROP, ship_rule

    def scores(recall, map50, stick):
        return {"flight": {"recall": {"ball": recall}},
                "original": {"map50": map50, "ap50": {"human": 0.95, "ball": 0.93, "stick": stick}}}

    base = scores(0.84, 0.90, 0.82)
    assert ship_rule(base, scores(0.90, 0.90, 0.82 - MAX_DROP + 1e-4)) == (True, [])
    ok, why = ship_rule(base, scores(0.90, 0.90, 0.80))
    assert not ok and "stick" in why[0]
    ok, why = ship_rule(base, scores(0.84, 0.91, 0.83))
    assert not ok and "no gain" in why[0]
