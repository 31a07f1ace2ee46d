"""Fine-tuning the shipped detector on motion-blurred fast movers (:func:`fine_tune`, and its command
``aprebot train detector-finetune``): render (or reuse) the original distribution and the
simulator's ``'flight'`` variant (balls at 3–8 m/s and moving sticks smeared over the exposure,
:mod:`aprebot_sim.tools.detector_data`), train from the existing model on a mix of both with a
checkpoint as it goes, and score the starting model and the fine-tuned one on a held-out set of
each. With ``--ship`` the fine-tuned model replaces the builtin one, its model card written, only
when :func:`ship_rule` holds: ball recall on the blurred set rises and no original-distribution
score (mAP@0.5, each class's AP@0.5) falls by more than :data:`MAX_DROP`.
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import sys
import time
from pathlib import Path

from aprebot.train.detector.data import concat, load_dataset

__all__ = ["MAX_DROP", "fine_tune", "ship_rule", "main"]

MAX_DROP = 0.01  #: the most an original-distribution score may fall for the fine-tuned model to ship


def _score(model_path, val, class_map=None) -> dict:
    from aprebot.train.detector.score import evaluate_model

    s = evaluate_model(model_path, val, class_map)
    return {"map50": s["map50"], "ap50": {k: v["ap50"] for k, v in s["per_class"].items()},
            "recall": s["recall"]["per_class"], "recall_score_min": s["recall"]["score_min"], "full": s}


def ship_rule(base: dict, cand: dict) -> tuple[bool, list[str]]:
    """Whether the candidate may replace the base model, and why not: ``base``/``cand`` hold
    ``original`` and ``flight`` scores of :func:`_score`."""
    why = []
    b, c = base["flight"]["recall"]["ball"], cand["flight"]["recall"]["ball"]
    if not (c is not None and b is not None and c > b):
        why.append(f"ball recall on blurred fast movers {b} -> {c}: no gain")
    for key, bv, cv in [("map50", base["original"]["map50"], cand["original"]["map50"])] + [
            (f"ap50 {k}", base["original"]["ap50"][k], cand["original"]["ap50"][k]) for k in base["original"]["ap50"]]:
        if bv is not None and (cv is None or cv < bv - MAX_DROP):
            why.append(f"original {key} {bv} -> {cv}: drops by more than {MAX_DROP}")
    return not why, why


def fine_tune(args, command: str, say) -> dict:
    from aprebot.config import load_config
    from aprebot.core.frames import rig_from_config
    from aprebot.core.model_hash import stamp_model_hash
    from aprebot.train.detector.card import model_card, write_model_card
    from aprebot.train.detector.export import export_onnx, write_metadata
    from aprebot.train.detector.init import onnx_architecture
    from aprebot.train.detector.latency import latency_images, measure_latency
    from aprebot.train.detector.loop import train_model
    from aprebot.train.settings import DetectorTrainSettings
    from aprebot_sim.tools.detector_data import render_dataset

    t_all = time.perf_counter()
    cfg = load_config(getattr(args, "config", ()), getattr(args, "sets", ()))
    rig = rig_from_config(cfg)
    data, s = Path(args.data), args.seed
    sets = {}
    for key, folder, n, split, variant in [
            ("val", f"val-s{s}", args.val_images, 1, ""), ("flight_val", f"flight-val-s{s}", args.flight_val_images, 1, "flight"),
            ("train", f"train-s{s}", args.images, 0, ""), ("flight_train", f"flight-train-s{s}", args.flight_images, 0, "flight")]:
        if n <= 0:
            continue
        info = render_dataset(data / folder, n, rig=rig, seed=s, split=split, workers=args.workers, progress=say,
                              variant=variant)
        sets[key] = (load_dataset(info["folder"], n), {k: info[k] for k in ("folder", "images", "rendered", "seconds")})
    train = concat(*[sets[k][0] for k in ("train", "flight_train") if k in sets])
    init = Path(args.init)
    arch = onnx_architecture(init)
    arch.pop("classes", None)
    run = Path(args.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    settings = DetectorTrainSettings.from_config(cfg, epochs=args.epochs, lr=args.lr, warmup_iters=args.warmup, seed=s,
                                                 init=str(init), checkpoint=str(run / "checkpoint.pt"),
                                                 checkpoint_every=args.checkpoint_every, **arch)
    model, info = train_model(train, settings, say)
    cand = run / "detector.onnx"
    meta = {"aprebot_seed": s, "aprebot_command": command, "aprebot_train_images": len(train),
            "aprebot_val_images": len(sets["val"][0]), "aprebot_epochs": args.epochs, "aprebot_init": init.name}
    export_onnx(model, cand, train.class_names, meta)
    stamp_model_hash(cand)
    say("scoring the starting and the fine-tuned model on both held-out sets")
    scores = {}
    for name, path in (("base", init), ("fine_tuned", cand)):
        scores[name] = {"original": _score(path, sets["val"][0]), "flight": _score(path, sets["flight_val"][0])}
    ok, why = ship_rule(scores["base"], scores["fine_tuned"])
    summary = {"command": command, "ship_rule_holds": ok, "why_not": why, "train": info,
               "data": {k: v[1] for k, v in sets.items()},
               "scores": {m: {d: {k: v for k, v in sc.items() if k != "full"} for d, sc in ds.items()}
                          for m, ds in scores.items()}}
    (run / "comparison.json").write_text(json.dumps(summary, indent=2) + "\n")
    say(f"ship rule {'holds' if ok else 'fails: ' + '; '.join(why)}")
    if ok and args.ship:
        out = Path(args.out)
        val = sets["val"][0]
        write_metadata(cand, {"aprebot_map50": scores["fine_tuned"]["original"]["map50"],
                              "aprebot_ap50": json.dumps(scores["fine_tuned"]["original"]["ap50"])})
        stamp_model_hash(cand)
        say("measuring latency (one core, one thread)")
        latency = measure_latency(cand, latency_images(val))
        tmp = out.with_name(f".{out.name}.tmp")
        shutil.copyfile(cand, tmp)
        tmp.replace(out)
        data_info = {"train": sets["train"][1], "flight_train": sets["flight_train"][1], "val": sets["val"][1],
                     "flight_val": sets["flight_val"][1]}
        from aprebot_sim.tools.detector_data import FLIGHT_VERSION, GENERATOR_VERSION

        data_info.update(generator=GENERATOR_VERSION, flight_generator=FLIGHT_VERSION)
        card = model_card(out, train, val, settings, info, scores["fine_tuned"]["original"]["full"], latency,
                          command=command, data_info=data_info)
        card.update(init=init.name, init_sha256=args.init_sha256, lr=args.lr, warmup_iters=args.warmup,
                    batchnorm_frozen=info["batchnorm_frozen"],
                    evaluation_flight=scores["fine_tuned"]["flight"]["full"],
                    before={d: {k: v for k, v in sc.items() if k != "full"} for d, sc in scores["base"].items()},
                    wall_seconds=round(time.perf_counter() - t_all, 1))
        write_model_card(out, card)
        summary["shipped"] = str(out)
        (run / "comparison.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def main(argv=None) -> int:
    from aprebot.config import load_config
    from aprebot.core.model_hash import file_sha256
    from aprebot.perception.camera.detector import builtin_model_path
    from aprebot.train.settings import finetune_value

    ap = argparse.ArgumentParser(prog="aprebot train detector-finetune", description=__doc__.split("\n\n")[0])
    ap.add_argument("--init", default=str(builtin_model_path()), help="model to start from (default: the builtin one)")
    ap.add_argument("--images", type=int, default=3000, help="original-distribution training renders (default 3000)")
    ap.add_argument("--flight-images", type=int, default=3000, help="motion-blurred training renders (default 3000)")
    ap.add_argument("--val-images", type=int, default=1000, help="original held-out renders (default 1000)")
    ap.add_argument("--flight-val-images", type=int, default=1000, help="motion-blurred held-out renders (default 1000)")
    ap.add_argument("--epochs", type=int, default=None, help="passes (default: train_detector_finetune.epochs, 3)")
    ap.add_argument("--lr", type=float, default=None, help="peak learning rate (default: train_detector_finetune.lr, "
                                                           "5e-4)")
    ap.add_argument("--warmup", type=int, default=None, help="warm-up iterations (default: "
                                                             "train_detector_finetune.warmup_iters, 50)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default="runs/detector-data", help="render folder, reused (default runs/detector-data)")
    ap.add_argument("--run-dir", default=None, help="checkpoint, candidate model and comparison.json "
                                                    "(default runs/detector-ft-s<seed>)")
    ap.add_argument("--checkpoint-every", type=int, default=None, help="iterations between checkpoints (default: "
                                                                       "train_detector_finetune.checkpoint_every, 50)")
    ap.add_argument("--workers", type=int, default=2, help="rendering processes (default 2)")
    ap.add_argument("--ship", action="store_true", help="replace --out by the fine-tuned model when the ship rule holds")
    ap.add_argument("--out", default=str(builtin_model_path()), help="model file --ship writes (default: the builtin one)")
    ap.add_argument("--config", action="append", default=[], metavar="FILE",
                    help="config overlay over config/default.yaml and train.yaml (repeatable, applied in order)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                    help="override one config key, e.g. --set train_detector.batch=16 (repeatable, applied last)")
    args = ap.parse_args(argv)
    cfg = load_config(args.config, args.sets)  # the options given override the config's values
    for name, key in (("epochs", "epochs"), ("lr", "lr"), ("warmup", "warmup_iters"),
                      ("checkpoint_every", "checkpoint_every")):
        if getattr(args, name) is None:
            setattr(args, name, finetune_value(cfg, key))
    args.run_dir = args.run_dir or f"runs/detector-ft-s{args.seed}"
    args.init_sha256 = file_sha256(args.init) if Path(args.init).is_file() else None
    argv = sys.argv[1:] if argv is None else list(argv)
    command = " ".join(["aprebot train detector-finetune", *map(shlex.quote, argv)])

    def say(text: str) -> None:
        print(time.strftime("%H:%M:%S"), text, file=sys.stderr, flush=True)

    summary = fine_tune(args, command, say)
    print(json.dumps(summary["scores"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
