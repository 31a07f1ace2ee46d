"""The ONNX export of a trained actor, checked against torch (:func:`export_onnx`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["export_onnx"]


def export_onnx(actor, path: Path, n_obs: int, metadata: dict) -> Path:
    """Export the torch module ``actor`` (``obs`` (n, n_obs) → ``action``) to ONNX at ``path``
    with ``metadata`` (str → str), checked against torch on random inputs; written whole or not
    at all (a temporary file is renamed)."""
    import onnx
    import onnxruntime as ort
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.onnx")
    torch.onnx.export(actor, (torch.zeros(2, n_obs),), str(tmp), input_names=["obs"], output_names=["action"],
                      dynamic_axes={"obs": {0: "n"}, "action": {0: "n"}}, opset_version=17, dynamo=False)
    m = onnx.load(str(tmp))
    del m.metadata_props[:]
    for k, v in metadata.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(tmp))
    sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
    obs = np.random.default_rng(0).normal(size=(6, n_obs)).astype(np.float32)
    with torch.no_grad():
        ref = actor(torch.from_numpy(obs)).numpy()
    err = float(np.abs(sess.run(None, {"obs": obs})[0] - ref).max())
    if err > 1e-4:
        raise RuntimeError(f"{tmp}: onnxruntime differs from torch by {err:.2e}")
    tmp.replace(path)
    return path
