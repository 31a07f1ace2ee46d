"""Start training from an existing detector (:func:`init_from`): a checkpoint of :func:`save_checkpoint`
or an exported ONNX model of :func:`~aprebot.train.detector.export.export_onnx`; torch and onnx on first use.

The export folds every BatchNorm into the convolution before it, so an ONNX model gives each
convolution its folded weight and bias: the network takes them with the BatchNorm after it set
to the identity (running mean 0, variance 1 − ε, weight 1, bias the folded one). Trained further,
such a network keeps its BatchNorm statistics frozen (:func:`freeze_batchnorm`) and learns the
convolutions and the BatchNorm's affine part, which stays an exact fold on the next export.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aprebot.train.detector.model import TinyYolo, _torch

__all__ = ["init_from", "load_onnx_weights", "freeze_batchnorm", "save_checkpoint", "load_checkpoint",
           "onnx_architecture"]

_ARCH_KEYS = ("channels", "head_channels", "imgsz", "act", "stem_block")


def onnx_architecture(path) -> dict:
    """The TinyYolo shape of an exported model, from its model card (the .json beside it): channels,
    head_channels, imgsz (w, h), act, stem_block, classes; {} when there is no card."""
    import json

    card = Path(path).with_suffix(".json")
    if not card.is_file():
        return {}
    c = json.loads(card.read_text())
    return {"channels": tuple(c["channels"]), "head_channels": tuple(c["head_channels"]),
            "imgsz": tuple(c["input_wh"]), "act": c.get("activation", "relu"),
            "stem_block": bool(c.get("stride4_block", False)), "classes": tuple(c["classes"])}


def _module_name(node_name: str) -> str:
    """'/down3/down3.1/m.0/m.0.0/m.0.0.0/Conv' → 'down3.1.m.0.0.0' (torch's ONNX scope names
    repeat the parent's name in each child's)."""
    parts = [p for p in node_name.strip("/").split("/")[:-1] if p]
    names: list[str] = []
    for p in parts:
        if names and p.startswith(names[-1] + "."):
            names[-1] = p
        else:
            names.append(p)
    return ".".join(names)


def load_onnx_weights(model, path) -> int:
    """Copy the (BatchNorm-folded) convolution weights of the ONNX ``path`` into ``model`` (a
    :func:`TinyYolo` of the same shape), each BatchNorm after a convolution made the identity plus
    the folded bias; the number of convolutions loaded. ValueError on any mismatch."""
    import onnx
    from onnx import numpy_helper

    torch = _torch()
    graph = onnx.load(str(path)).graph
    inits = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    modules = dict(model.named_modules())
    convs = [n for n in graph.node if n.op_type == "Conv"]
    torch_convs = [k for k, m in modules.items() if isinstance(m, torch.nn.Conv2d)]
    if len(convs) != len(torch_convs):
        raise ValueError(f"{path}: {len(convs)} convolutions, the network has {len(torch_convs)}")
    done = set()
    with torch.no_grad():
        for node in convs:
            name = _module_name(node.name)
            conv = modules.get(name)
            if not isinstance(conv, torch.nn.Conv2d):
                raise ValueError(f"{path}: convolution {node.name!r} has no counterpart {name!r} in the network")
            w = inits[node.input[1]]
            b = inits[node.input[2]] if len(node.input) > 2 else np.zeros(w.shape[0], np.float32)
            if tuple(conv.weight.shape) != w.shape:
                raise ValueError(f"{path}: {name} weight {w.shape}, the network's {tuple(conv.weight.shape)}")
            conv.weight.copy_(torch.from_numpy(np.array(w, dtype=np.float32)))
            if conv.bias is not None:
                conv.bias.copy_(torch.from_numpy(np.array(b, dtype=np.float32)))
            else:  # conv → BatchNorm → act: the BatchNorm carries the folded bias
                parent, _, idx = name.rpartition(".")
                bn = modules.get(f"{parent}.{int(idx) + 1}") if idx.isdigit() else None
                if not isinstance(bn, torch.nn.BatchNorm2d):
                    raise ValueError(f"{path}: {name} has no bias and no BatchNorm after it")
                bn.weight.fill_(1.0)
                bn.bias.copy_(torch.from_numpy(np.array(b, dtype=np.float32)))
                bn.running_mean.zero_()
                bn.running_var.fill_(1.0 - bn.eps)
            done.add(name)
    if done != set(torch_convs):
        raise ValueError(f"{path}: convolutions not loaded: {sorted(set(torch_convs) - done)}")
    return len(done)


def freeze_batchnorm(model) -> None:
    """Keep every BatchNorm's running statistics as they are (eval mode) while the rest trains;
    call after each ``model.train()``."""
    torch = _torch()
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()


def save_checkpoint(path, model, ema, opt, state: dict) -> None:
    """Write the weights, the EMA weights, the optimiser and ``state`` (iteration, epoch, rng) to
    ``path`` atomically."""
    torch = _torch()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save({"model": model.state_dict(), "ema": ema.model.state_dict(), "ema_updates": ema.updates,
                "opt": opt.state_dict(), "state": state}, tmp)
    tmp.replace(path)


def load_checkpoint(path) -> dict:
    torch = _torch()
    return torch.load(str(path), map_location="cpu", weights_only=False)


def init_from(path, nc: int, **arch):
    """A :func:`TinyYolo` holding the weights of ``path``: a ``.pt`` checkpoint (its EMA weights,
    BatchNorm statistics included) or an exported ``.onnx`` model (folded; train it with
    :func:`freeze_batchnorm`); (model, folded: bool)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such model or checkpoint to start from")
    model = TinyYolo(nc, **{k: v for k, v in arch.items() if k in _ARCH_KEYS})
    if path.suffix == ".onnx":
        load_onnx_weights(model, path)
        return model, True
    ck = load_checkpoint(path)
    model.load_state_dict(ck["ema"])
    return model, bool(ck.get("state", {}).get("folded", False))
