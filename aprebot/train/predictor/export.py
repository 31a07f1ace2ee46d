"""ONNX export of the one-step cell (``torch.onnx.export(..., dynamo=False)``) with the metadata
the runtime checks (``features_version``, ``step_s``, ``hidden``) and the model card."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from aprebot.perception.predict.features import FEATURES_VERSION, N_FEATURES, STEP_S

__all__ = ["export_onnx", "set_card"]


def export_onnx(model, path, card: dict | None = None) -> Path:
    """Write ``model`` (a :class:`~aprebot.train.predictor.model.OneStepLSTM`) to ``path``; check
    that onnxruntime gives torch's outputs."""
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    x = torch.zeros(2, N_FEATURES)
    h = torch.zeros(2, model.hidden)
    tmp = path.with_name(path.stem + ".tmp.onnx")
    torch.onnx.export(model, (x, h, h.clone()), str(tmp), input_names=["x", "h", "c"],
                      output_names=["y", "h_out", "c_out"],
                      dynamic_axes={k: {0: "n"} for k in ("x", "h", "c", "y", "h_out", "c_out")},
                      opset_version=17, dynamo=False)
    m = onnx.load(str(tmp))
    meta = {"features_version": str(FEATURES_VERSION), "step_s": repr(STEP_S), "hidden": str(model.hidden),
            "card": json.dumps(card or {})}
    del m.metadata_props[:]
    for k, v in meta.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(tmp))
    _check(model, tmp)
    tmp.replace(path)
    return path


def set_card(path, card: dict) -> None:
    """Replace the card in the model's metadata."""
    import onnx

    m = onnx.load(str(path))
    for e in m.metadata_props:
        if e.key == "card":
            e.value = json.dumps(card)
    onnx.save(m, str(path))


def _check(model, path) -> None:
    import onnxruntime as ort

    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, N_FEATURES)).astype(np.float32)
    h = rng.normal(size=(5, model.hidden)).astype(np.float32) * 0.1
    c = rng.normal(size=(5, model.hidden)).astype(np.float32) * 0.1
    y, h1, c1 = sess.run(None, {"x": x, "h": h, "c": c})
    with torch.no_grad():
        ty, th, tc = model(torch.from_numpy(x), torch.from_numpy(h), torch.from_numpy(c))
    err = max(float(np.abs(y - ty.numpy()).max()), float(np.abs(h1 - th.numpy()).max()))
    if err > 1e-4:
        raise RuntimeError(f"{path}: onnxruntime differs from torch by {err:.2e}")
