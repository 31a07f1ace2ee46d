"""``aprebot train``: the project's learned parts, trained on data the simulator renders
(the 2-D detector; the [sim] extra renders, the [train] extra trains)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from aprebot.cli.common import UsageError, add_config_args, clear_errors, require_extras, resolve

__all__ = ["add_parser", "HANDLERS"]

#: ``aprebot train detector`` defaults: about 23 minutes on a 2-core machine
DETECTOR_TRAIN_IMAGES, DETECTOR_VAL_IMAGES, DETECTOR_EPOCHS = 10000, 1000, 11
DETECTOR_DATA_DIR = "runs/detector-data"
PREDICTOR_DATA_DIR = "runs/predictor-data"
PREDICTOR_QUICK_DIR = "runs/predictor-quick"


def add_parser(sub) -> None:
    tr = sub.add_parser("train", help="train the project's learned parts in the simulator (the 2-D detector, the "
                                      "short-horizon predictor)")
    tsub = tr.add_subparsers(dest="train_command", required=True, metavar="WHAT")
    td = tsub.add_parser("detector", help="render a labelled data set in the simulator, train the 2-D detector on the "
                                          "CPU, export it as ONNX and report mAP@0.5 on held-out renders")
    td.add_argument("--images", type=int, default=DETECTOR_TRAIN_IMAGES, metavar="N",
                    help=f"training renders (default {DETECTOR_TRAIN_IMAGES})")
    td.add_argument("--val-images", type=int, default=DETECTOR_VAL_IMAGES, metavar="N",
                    help=f"held-out renders for mAP@0.5 (default {DETECTOR_VAL_IMAGES})")
    td.add_argument("--epochs", type=int, default=DETECTOR_EPOCHS, metavar="E",
                    help=f"passes over the training renders (default {DETECTOR_EPOCHS})")
    td.add_argument("--seed", type=int, default=0, help="seed of the renders and the training (default 0)")
    td.add_argument("--data", default=DETECTOR_DATA_DIR, metavar="DIR",
                    help=f"where the renders go, reused when present for the same seed (default {DETECTOR_DATA_DIR})")
    td.add_argument("--out", metavar="PATH", help="model file to write (default: the builtin model "
                                                  "aprebot/models/detector.onnx); its model card .json goes beside it")
    td.add_argument("--eval-only", action="store_true",
                    help="train nothing: measure mAP@0.5 (and the latency) of --model on the held-out renders")
    td.add_argument("--model", metavar="PATH", help="with --eval-only: the ONNX model to score (default: the "
                                                    "config's detector.model), classes mapped by detector.class_map")
    td.add_argument("--workers", type=int, default=None, metavar="W",
                    help="rendering processes (default: CPU count)")
    td.add_argument("--json", action="store_true", help="print the model card (or the scores) as one JSON object")
    add_config_args(td)
    tp = tsub.add_parser("predictor", help="record trajectories in the simulator as the LiDAR pipeline reports them, "
                                           "train the short-horizon LSTM predictor, export it as ONNX with its model "
                                           "card and score it on held-out trajectories (resumes when run again)")
    tp.add_argument("--quick", action="store_true", help="a smoke run (~1 min: 2 trials, 1 epoch, no scoring) into "
                                                         f"{PREDICTOR_QUICK_DIR}/ unless --out")
    tp.add_argument("--out", metavar="PATH", help="model file to write (default: the builtin model "
                                                  "aprebot/models/predictor.onnx); predictor.json and .md go beside it")
    tp.add_argument("--seed", type=int, default=0, help="seed of the training trials and of the training (default 0)")
    tp.add_argument("--data", metavar="DIR", help=f"where the recorded trials go, reused (default "
                                                  f"{PREDICTOR_DATA_DIR}/train-s<seed>)")
    tp.add_argument("--workers", type=int, default=None, metavar="W", help="recording processes (default: CPU count)")
    tp.add_argument("--json", action="store_true", help="print the model card as one JSON object")
    add_config_args(tp)


def _detector_command(args) -> str:
    """The canonical command line of a training run (what the model card records)."""
    parts = ["aprebot", "train", "detector", "--images", str(args.images), "--val-images", str(args.val_images),
             "--epochs", str(args.epochs), "--seed", str(args.seed)]
    parts += [x for f in args.config for x in ("--config", f)] + [x for kv in args.sets for x in ("--set", kv)]
    return " ".join(parts)


@clear_errors()
def cmd_train(args) -> int:
    if args.train_command == "predictor":
        return _cmd_predictor(args)
    return _cmd_detector(args)


def _cmd_predictor(args) -> int:
    import os

    from aprebot.perception.predict.model import builtin_model_path

    require_extras("train predictor", "sim", "eval", "train")
    cfg, tree = resolve(args, tree=False)
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, found {args.seed}")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    from aprebot.eval.predictor import EVAL_DIR
    from aprebot.train.predictor import run as tp

    settings = tp.QUICK if args.quick else tp.FULL
    if args.quick:
        out = Path(args.out) if args.out else Path(PREDICTOR_QUICK_DIR) / "predictor.onnx"
        data = Path(args.data) if args.data else Path(PREDICTOR_QUICK_DIR) / f"data-s{args.seed}"
    else:
        out = Path(args.out) if args.out else builtin_model_path()
        data = Path(args.data) if args.data else Path(PREDICTOR_DATA_DIR) / f"train-s{args.seed}"
    parts = ["aprebot", "train", "predictor", *(["--quick"] if args.quick else []), "--seed", str(args.seed)]
    parts += [x for f in args.config for x in ("--config", f)] + [x for kv in args.sets for x in ("--set", kv)]
    say = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    card = tp.train_predictor(out=out, data_dir=data, eval_dir=EVAL_DIR, run=settings, seed=args.seed, config=cfg,
                              config_files=args.config, sets=args.sets, tree=tree, workers=workers,
                              command=" ".join(parts), progress=say)
    if args.json:
        print(json.dumps(card))
    else:
        j, md = tp.card_paths(out)
        print(f"wrote {out} ({card['parameters']} parameters), {j} and {md}; {card['data']['samples']} samples, "
              f"trained {card['train_seconds'] / 60:.1f} min, {card['wall_seconds'] / 60:.1f} min in all")
    return 0


def _cmd_detector(args) -> int:
    import os

    from aprebot.perception.camera.detector import DetectorError

    # rendering needs the simulator; training (not --eval-only) torch as well
    require_extras("train detector", "sim", *(() if args.eval_only else ("train",)))
    cfg, _ = resolve(args, tree=False)
    for name, value, low in (("--images", args.images, 1), ("--val-images", args.val_images, 1),
                             ("--epochs", args.epochs, 1), ("--seed", args.seed, 0)):
        if value < low:
            raise UsageError(f"{name} must be >= {low}, found {value}")
    if args.model and not args.eval_only:
        raise UsageError("--model goes with --eval-only (training writes --out)")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    try:
        return _train_detector(args, cfg, workers)
    except DetectorError as exc:
        raise UsageError(str(exc)) from None


def _train_detector(args, cfg, workers: int) -> int:
    from aprebot.train import detector as dt
    from aprebot.eval.trial import render_detector_data
    from aprebot.perception.camera.detector import DetectorError, builtin_model_path

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    data = Path(args.data)
    if args.eval_only:
        model = Path(args.model) if args.model else None
        if model is None:
            model = builtin_model_path() if cfg.detector.model == "builtin" else Path(cfg.detector.model)
        if not model.is_file():
            hint = f"; `{'aprebot train detector'}` makes it" if model == builtin_model_path() else ""
            raise DetectorError(f"{model}: no such detector model file{hint}")
    val_info = render_detector_data(data / f"val-s{args.seed}", args.val_images, config=cfg, seed=args.seed, split=1,
                                    workers=workers, progress=say)
    try:
        val = dt.load_dataset(val_info["folder"], args.val_images)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.eval_only:
        say(f"scoring {model} on {len(val)} held-out renders (seed {args.seed})")
        score = dt.evaluate_model(model, val, cfg.detector.class_map, nms_iou=cfg.detector.nms_iou)
        score["model"] = str(model)
        score["latency_one_core"] = dt.measure_latency(model, dt.latency_images(val))
        text = dt.format_score(score) + "\n" + dt.format_latency(score["latency_one_core"])
        print(json.dumps(score) if args.json else text)
        return 0
    train_info = render_detector_data(data / f"train-s{args.seed}", args.images, config=cfg, seed=args.seed, split=0,
                                      workers=workers, progress=say)
    try:
        train = dt.load_dataset(train_info["folder"], args.images)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else builtin_model_path()
    settings = dt.TrainSettings(epochs=args.epochs, seed=args.seed)
    data_info = {"train": {k: train_info[k] for k in ("folder", "images", "rendered", "seconds")},
                 "val": {k: val_info[k] for k in ("folder", "images", "rendered", "seconds")},
                 "generator": train_info["meta"]["generator"]}
    card = dt.train_detector(train, val, out, settings=settings, command=_detector_command(args), data_info=data_info,
                             progress=say, nms_iou=cfg.detector.nms_iou)
    if args.json:
        print(json.dumps(card))
    else:
        print(dt.format_score(card["evaluation"]))
        print(dt.format_latency(card["latency_one_core"]))
        print(f"wrote {out} ({card['file_bytes'] / 1e6:.2f} MB, {card['parameters']} parameters) and "
              f"{dt.model_card_path(out)}; trained {card['train_seconds'] / 60:.1f} min")
    return 0


HANDLERS = {"train": cmd_train}
