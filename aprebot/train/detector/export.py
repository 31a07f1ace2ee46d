"""ONNX export of the detector in YOLOv8's layout (input ``images`` (1, 3, 224, 384) RGB in
[0, 1], output ``output0`` (1, 4 + nc, 1764): cx, cy, w, h in input px and class scores) and its
string metadata; torch and onnx are imported on first use."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

from aprebot.train.detector.model import STRIDES, _torch

__all__ = ["export_onnx", "write_metadata"]


def export_onnx(model, path, class_names: Sequence[str], metadata: dict | None = None) -> Path:
    """Write ``model`` as a YOLOv8-layout ONNX file with ultralytics-style metadata (names,
    imgsz [h, w], stride, task) plus ``metadata``; the path."""
    torch = _torch()
    try:
        import onnx  # noqa: F401  (torch.onnx.export needs it)
    except ImportError:
        raise ImportError("exporting the detector needs the onnx package: pip install onnx") from None
    import copy
    import warnings

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = copy.deepcopy(model).float().eval()
    m.export = True
    W, H = m.imgsz
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(m, torch.zeros(1, 3, H, W), str(tmp), input_names=["images"], output_names=["output0"],
                          opset_version=17, dynamo=False, do_constant_folding=True)
    meta = {"names": str({i: n for i, n in enumerate(class_names)}), "imgsz": str([H, W]),
            "stride": str(max(STRIDES)), "task": "detect", "batch": "1",
            "description": "APREBot detector for the simulator's humans, balls and sticks (aprebot train detector)",
            "author": "aprebot", "license": "BSD-3-Clause"}
    meta.update({k: str(v) for k, v in (metadata or {}).items()})
    write_metadata(tmp, meta)
    os.replace(tmp, path)
    return path


def write_metadata(path, metadata: dict) -> None:
    """Set (replace) string metadata props of an ONNX file in place."""
    import onnx

    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    props.update({k: str(v) for k, v in metadata.items()})
    del model.metadata_props[:]
    for k, v in props.items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))
