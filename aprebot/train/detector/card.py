"""The model card: the JSON file beside a trained model (:func:`model_card_path`) recording how
it was made and how it scored (mAP@0.5, latency in ms, training time in s)."""

from __future__ import annotations

import json
from pathlib import Path

from aprebot.core.model_hash import file_sha256
from aprebot.train.detector.model import STRIDES

__all__ = ["model_card_path", "model_card", "write_model_card"]


def model_card_path(model_path) -> Path:
    """The model card beside a model file: ``detector.onnx`` → ``detector.json``."""
    return Path(model_path).with_suffix(".json")


def model_card(out_path, train, val, settings, info: dict, score: dict, latency: dict, *, command: str,
               data_info: dict) -> dict:
    """The card of the model at ``out_path`` (its metadata already written: the card holds the
    file's final sha256): ``train`` and ``val``
    the data sets, ``settings`` the :class:`~aprebot.train.settings.DetectorTrainSettings`, ``info``
    the training summary, ``score`` of :func:`~aprebot.train.detector.score.evaluate_model`,
    ``latency`` of :func:`~aprebot.train.detector.latency.measure_latency`."""
    out_path = Path(out_path)
    return {
        "model": out_path.name, "command": command, "seed": settings.seed,
        "train_images": len(train), "val_images": len(val), "data": data_info,
        "epochs": settings.epochs, "batch": settings.batch, "iterations": info["iterations"],
        "train_seconds": info["train_seconds"], "bf16_autocast": info["bf16"],
        "input_wh": list(settings.imgsz), "strides": list(STRIDES), "classes": list(train.class_names),
        "channels": list(settings.channels), "head_channels": list(settings.head_channels),
        "activation": settings.act, "stride4_block": settings.stem_block,
        "parameters": info["parameters"], "file_bytes": out_path.stat().st_size,
        "map50": score["map50"], "ap50": {k: v["ap50"] for k, v in score["per_class"].items()},
        "evaluation": score, "latency_one_core": latency,
        "sha256": file_sha256(out_path),  # checked when the model loads (aprebot.core.model_hash)
    }


def write_model_card(out_path, card: dict) -> Path:
    """Write ``card`` as :func:`model_card_path` of ``out_path``; that path."""
    path = model_card_path(out_path)
    path.write_text(json.dumps(card, indent=2) + "\n")
    return path
