"""The rendered detector data set in memory: :class:`DetectionSet` (images, xyxy px boxes, classes)
and :func:`load_dataset`, which reads a folder of ``meta.json`` and ``shard-*.npz``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DetectionSet", "load_dataset", "concat"]


@dataclass
class DetectionSet:
    """Images (each (H, W, 3) uint8 RGB, sizes may differ) with per-image ``boxes`` (k, 4)
    float32 xyxy px and ``classes`` (k,) int64 into ``class_names``."""

    images: list
    boxes: list
    classes: list
    class_names: tuple[str, ...]
    meta: dict

    def __len__(self) -> int:
        return len(self.images)


def load_dataset(folder, images: int | None = None) -> DetectionSet:
    """The first ``images`` images (all when None) of a rendered data-set folder."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{folder}: not a detector data set (meta.json: {exc})") from None
    shards = []
    for f in sorted(folder.glob("shard-*.npz")):
        try:
            a, b = (int(x) for x in f.stem.split("-")[1:3])
        except ValueError:
            continue
        shards.append((a, b, f))
    shards.sort()
    out = DetectionSet([], [], [], tuple(meta["classes"]), meta)
    want = images if images is not None else (shards[-1][1] if shards else 0)
    for a, b, f in shards:
        if a != len(out.images) or a >= want:
            break
        with np.load(f) as z:
            imgs, boxes, classes, owner = z["images"], z["boxes"], z["classes"], z["image"]
        for k in range(min(b, want) - a):
            sel = owner == k
            out.images.append(imgs[k])
            out.boxes.append(boxes[sel].astype(np.float32))
            out.classes.append(classes[sel].astype(np.int64))
    if len(out.images) < want:
        raise ValueError(f"{folder}: holds {len(out.images)} consecutive images from 0, {want} wanted")
    return out


def concat(*sets: DetectionSet) -> DetectionSet:
    """One set of the images of ``sets`` in order (the same class names); meta lists theirs."""
    if not sets:
        raise ValueError("concat needs at least one set")
    names = sets[0].class_names
    if any(s.class_names != names for s in sets):
        raise ValueError(f"class names differ: {[s.class_names for s in sets]}")
    return DetectionSet([i for s in sets for i in s.images], [b for s in sets for b in s.boxes],
                        [c for s in sets for c in s.classes], names, {"parts": [s.meta for s in sets]})
