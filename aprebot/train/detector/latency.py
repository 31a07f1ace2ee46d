"""Latency of a detector model (ms) on one core, one thread, in a pinned child process
(:func:`measure_latency`), the images it is timed on (:func:`latency_images`) and its text."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from aprebot.train.detector.data import DetectionSet

__all__ = ["measure_latency", "latency_images", "format_latency"]


def _latency_main() -> None:
    """Child process of :func:`measure_latency`: argv model, images .npz, runs; JSON on stdout."""
    import sys

    from aprebot.eval.bench.tick import one_core

    path, images_npz, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
    core = one_core()["core"]
    from aprebot.perception.camera.detector import YoloOnnxDetector

    with np.load(images_npz) as z:
        images = [z[k] for k in sorted(z.files)]
    det = YoloOnnxDetector(path, [f"{i}:{i}" for i in range(1000)], score_min=0.1, threads=1)
    rounds = 5
    per = max(1, runs // rounds)
    times = {k: ([], []) for k in range(len(images))}
    for _ in range(rounds):  # interleaved rounds: a burst of load elsewhere spoils one, not all
        for k, img in enumerate(images):
            for _ in range(5):
                det.detect(img)
            ts, run_ts = [], []
            for _ in range(per):
                t = time.perf_counter()
                det.detect(img)
                ts.append(time.perf_counter() - t)
            for _ in range(per):
                t = time.perf_counter()
                det._run()
                run_ts.append(time.perf_counter() - t)
            times[k][0].append(ts)
            times[k][1].append(run_ts)
    out = {}
    for k, img in enumerate(images):
        det_t, run_t = (np.asarray(v) * 1e3 for v in times[k])
        out[f"{img.shape[1]}x{img.shape[0]}"] = {
            "detect_ms_median": round(float(np.median(det_t)), 3),
            "detect_ms_p90": round(float(np.percentile(det_t, 90)), 3),
            "detect_ms_quietest_round_median": round(float(np.median(det_t, axis=1).min()), 3),
            "onnxruntime_ms_median": round(float(np.median(run_t)), 3),
            "onnxruntime_ms_quietest_round_median": round(float(np.median(run_t, axis=1).min()), 3),
            "core": core, "runs": per * rounds}
    print(json.dumps(out))


def measure_latency(model_path, images: Sequence[np.ndarray] | None = None, runs: int = 100) -> dict:
    """Median time of ``detect`` (letterbox + onnxruntime + decode + NMS) and of the onnxruntime
    call alone, one thread, in a child process pinned to one core, per image size (ms): over all
    ``runs`` and over the quietest of 5 interleaved rounds (the machine may be shared).
    ``images``: RGB images (default: noise at 424×240 and 640×480)."""
    import subprocess
    import sys
    import tempfile

    if images is None:
        rng = np.random.default_rng(0)
        images = [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for w, h in ((424, 240), (640, 480))]
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "images.npz"
        np.savez(npz, **{f"i{k:02d}": img for k, img in enumerate(images)})
        child = "from aprebot.train.detector.latency import _latency_main; _latency_main()"
        proc = subprocess.run([sys.executable, "-c", child, str(model_path), str(npz), str(int(runs))],
                              capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"latency measurement failed: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def latency_images(data: DetectionSet) -> list:
    """A held-out render at 424×240 and one at 640×480 (rescaled where the set has none)."""
    found = {}
    for img in data.images:
        found.setdefault((img.shape[1], img.shape[0]), img)
    return [found[wh] if wh in found else cv2.resize(data.images[0], wh, interpolation=cv2.INTER_LINEAR)
            for wh in ((424, 240), (640, 480))]


def format_latency(latency: dict) -> str:
    return ("latency on one core, one thread (letterbox + onnxruntime + decode + NMS, median): " + ", ".join(
        f"{k} {v['detect_ms_median']:.2f} ms (onnxruntime {v['onnxruntime_ms_median']:.2f} ms)"
        for k, v in latency.items()))
