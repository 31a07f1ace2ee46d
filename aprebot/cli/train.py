"""``aprebot train``: the project's learned parts, trained on data the simulator renders
(the 2-D detector; the [sim] extra renders, the [train] extra trains).

Every run's hyper-parameters are config sections (``config/train.yaml``,
:mod:`aprebot.train.settings`): ``--config FILE`` and ``--set KEY=VALUE`` reach them, ``--quick``
replaces the shipped defaults, and a command's own options (``--epochs``, ``--steps``, …) override
both."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from aprebot.cli.common import UsageError, add_config_args, clear_errors, load_cfg, require_extras, resolve

__all__ = ["add_parser", "HANDLERS"]

#: ``aprebot train detector`` defaults (with train_detector.epochs): about 23 minutes on a 2-core machine
DETECTOR_TRAIN_IMAGES, DETECTOR_VAL_IMAGES = 10000, 1000
DETECTOR_DATA_DIR = "runs/detector-data"
PREDICTOR_DATA_DIR = "runs/predictor-data"
PREDICTOR_QUICK_DIR = "runs/predictor-quick"
SKILLS_DIR, SKILLS_QUICK_DIR = "runs/skills-train", "runs/skills-quick"
MOTIONS_DIR, MOTIONS_QUICK_DIR = "runs/motions", "runs/motions-quick"
REFLEX_DIR, REFLEX_QUICK_DIR = "runs/reflex-train", "runs/reflex-quick"
OMNI_DIR, OMNI_QUICK_DIR = "runs/omni-train", "runs/omni-quick"


def add_parser(sub) -> None:
    tr = sub.add_parser("train", help="train the project's learned parts in the simulator (the 2-D detector, the "
                                      "short-horizon predictor, the evasive skills, the learned reflex)")
    tsub = tr.add_subparsers(dest="train_command", required=True, metavar="WHAT")
    td = tsub.add_parser("detector", help="render a labelled data set in the simulator, train the 2-D detector on the "
                                          "CPU, export it as ONNX and report mAP@0.5 on held-out renders")
    td.add_argument("--images", type=int, default=DETECTOR_TRAIN_IMAGES, metavar="N",
                    help=f"training renders (default {DETECTOR_TRAIN_IMAGES})")
    td.add_argument("--val-images", type=int, default=DETECTOR_VAL_IMAGES, metavar="N",
                    help=f"held-out renders for mAP@0.5 (default {DETECTOR_VAL_IMAGES})")
    td.add_argument("--epochs", type=int, default=None, metavar="E",
                    help="passes over the training renders (default: the config's train_detector.epochs, 11)")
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
    tf = tsub.add_parser("detector-finetune", add_help=False,
                         help="fine-tune the shipped detector on motion-blurred fast movers (balls in flight, "
                              "moving sticks) mixed with the original renders; --ship replaces it only when ball "
                              "recall on blurred balls rises and no original score falls by more than 0.01 "
                              "(`aprebot train detector-finetune --help` lists its options)")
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
    tpr = tsub.add_parser("predictor-rollout", help="write the predictor's whole rollout (history, then horizon with "
                                                    "its own predictions fed back) as one ONNX graph built from the "
                                                    "one-step model's weights, with its card; the runtime uses it "
                                                    "when it lies beside the model it was built from")
    tpr.add_argument("--model", metavar="PATH", help="the one-step model (default: the builtin model "
                                                     "aprebot/models/predictor.onnx)")
    tpr.add_argument("--out", metavar="PATH", help="graph file to write (default: <model stem>_rollout.onnx beside "
                                                   "the model); its card .json goes beside it")
    ts = tsub.add_parser("skills", help="optimise the evasive skills' joint trajectories (hop, dash, back-off, crouch, "
                                        "jump) with CMA-ES in the MuJoCo Go2 with the motors' torque-speed limit, over "
                                        "random entry states and dynamics; writes aprebot/models/skills.json and "
                                        "skills.md (resumes when run again)")
    ts.add_argument("--quick", action="store_true", help=f"a smoke run (~30 s) into {SKILLS_QUICK_DIR}/")
    ts.add_argument("--run-dir", metavar="DIR", help="where the search's checkpoint goes, one per generation, resumed "
                                                     f"when present (default {SKILLS_DIR}-s<seed>)")
    ts.add_argument("--seed", type=int, default=0, help="seed of the search and of the random starts (default 0)")
    ts.add_argument("--out", metavar="PATH", help="parameter file to write (default aprebot/models/skills.json)")
    ts.add_argument("--workers", type=int, default=None, metavar="W", help="processes (default: CPU count)")
    ts.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_config_args(ts)
    tmo = tsub.add_parser("motions", help="measure the body trajectories of the evasive motions (each skill, direction "
                                          "and intensity, and full-speed walks) from many entry states in the MuJoCo "
                                          "Go2, for the planned reflex; writes aprebot/models/motions.npz and its cards "
                                          "(resumes when run again)")
    tmo.add_argument("--quick", action="store_true", help=f"a smoke run (~5 s: one bin) into {MOTIONS_QUICK_DIR}/")
    tmo.add_argument("--seed", type=int, default=0, help="seed of the entry states (default 0)")
    tmo.add_argument("--out", metavar="PATH", help="table to write (default aprebot/models/motions.npz)")
    tmo.add_argument("--work", metavar="DIR", help=f"checkpoints (default {MOTIONS_DIR}-s<seed>)")
    tmo.add_argument("--workers", type=int, default=None, metavar="W", help="processes (default: CPU count)")
    tmo.add_argument("--json", action="store_true", help="print the card as one JSON object")
    add_config_args(tmo)
    tset = tsub.add_parser("reference-set", help="freeze the dodgeability oracle's reference set NAME from the skill "
                                                 "library as it is now (aprebot_sim/oracle/primitive_sets/NAME.json; a set "
                                                 "never changes once written)")
    tset.add_argument("name", help="the new set's name (e.g. ref-v3)")
    tset.add_argument("--description", default="", help="what the set is (its skills' provenance)")
    trf = tsub.add_parser("reflex", help="train the learned reflex with PPO over the evasive skills in the MuJoCo Go2 "
                                         "(balls and sticks from any direction, domain randomisation), export ONNX, "
                                         "model card and learning curve (resumes when run again)")
    _add_ppo_args(trf, "reflex", REFLEX_QUICK_DIR, REFLEX_DIR, quick="~1.5 min", minutes="60",
                  steps="env steps (decisions) to train (default: the config's train_reflex.total_steps)",
                  envs="environment processes (default one per CPU: the vectorised step waits for the slowest env, "
                       "and a skill simulates ~12 times longer than a walking decision)")
    trf.add_argument("--teacher", choices=("planned",), default=None,
                     help="instead of PPO, distil the chooser from this reflex policy's decisions in the same "
                          "environment (behaviour cloning; --envs sets the collecting processes)")
    add_config_args(trf)
    tom = tsub.add_parser("omni", help="train the Omni baseline (a PD-RiskNet re-implementation: PPO on the point "
                                       "cloud, planar velocity commands) in the MuJoCo Go2; export ONNX, model card "
                                       "and learning curve (resumes when run again)")
    _add_ppo_args(tom, "omni", OMNI_QUICK_DIR, OMNI_DIR, quick="~20 s", minutes="60; the project's limit is 75",
                  steps="PPO steps (40 ms decisions; default: the config's train_omni.total_steps)",
                  envs="environment processes (default one per CPU)")
    tom.add_argument("--distractors", type=float, default=None, metavar="F",
                     help="share of the episodes with no threat in view (a person walking past or standing, a "
                          "ball at rest; default: the config's train_omni_env.distractor_fraction, 0.35)")
    add_config_args(tom)


def _add_ppo_args(p, name: str, quick_dir: str, run_prefix: str, *, quick: str, minutes: str, steps: str,
                  envs: str) -> None:
    """The options a PPO training command takes (``train reflex``, ``train omni``)."""
    p.add_argument("--quick", action="store_true", help=f"a tiny run ({quick}) into {quick_dir}/")
    p.add_argument("--seed", type=int, default=0, help="seed of the environments and of PPO (default 0)")
    p.add_argument("--minutes", type=float, default=None, metavar="M",
                   help=f"wall-time budget over all resumptions (default: the config's train_{name}.budget_s, {minutes} "
                        "min; a larger one continues a run)")
    p.add_argument("--steps", type=int, default=None, metavar="N", help=steps)
    p.add_argument("--envs", type=int, default=None, metavar="N", help=envs)
    p.add_argument("--out", metavar="PATH", help=f"model file to write (default aprebot/models/{name}.onnx); "
                                                 f"{name}.json, {name}.md and {name}_curve.png go beside it")
    p.add_argument("--run-dir", metavar="DIR", help=f"checkpoints (default {run_prefix}-s<seed>)")
    p.add_argument("--json", action="store_true", help="print the model card as one JSON object")


def _detector_command(args, epochs: int) -> str:
    """The canonical command line of a training run (what the model card records)."""
    parts = ["aprebot", "train", "detector", "--images", str(args.images), "--val-images", str(args.val_images),
             "--epochs", str(epochs), "--seed", str(args.seed)]
    return " ".join(parts) + _config_words(args)


def _config_words(args) -> str:
    """`` --config FILE`` and `` --set KEY=VALUE`` of a command line, in order ('' when none)."""
    return "".join(f" --config {f}" for f in args.config) + "".join(f" --set {kv}" for kv in args.sets)


def _seed_and_workers(args) -> int:
    """Check ``--seed`` (and ``--workers`` where the command has it); the worker count to use."""
    import os

    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, found {args.seed}")
    workers = getattr(args, "workers", None)
    workers = workers if workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    return workers


@clear_errors()
def cmd_train(args) -> int:
    if args.train_command == "predictor":
        return _cmd_predictor(args)
    if args.train_command == "predictor-rollout":
        return _cmd_predictor_rollout(args)
    if args.train_command == "detector-finetune":
        require_extras("train detector-finetune", "sim", "train")
        from aprebot.train.detector.finetune import main as finetune_main

        return finetune_main(args.finetune_args)
    if args.train_command == "skills":
        return _cmd_skills(args)
    if args.train_command == "reflex":
        return _cmd_reflex(args)
    if args.train_command == "motions":
        return _cmd_motions(args)
    if args.train_command == "reference-set":
        return _cmd_reference_set(args)
    if args.train_command == "omni":
        return _cmd_omni(args)
    return _cmd_detector(args)


def _cmd_motions(args) -> int:
    require_extras("train motions", "sim")
    from aprebot.train.motions import measure_motions
    from aprebot.train.settings import MotionsSettings

    workers = _seed_and_workers(args)
    cfg = MotionsSettings.from_config(load_cfg(args), quick=args.quick, seed=args.seed,
                                      **({} if args.quick else {"workers": workers}))
    if args.quick:
        out = Path(args.out) if args.out else Path(MOTIONS_QUICK_DIR) / "motions.npz"
    else:
        out = Path(args.out) if args.out else None
    work = Path(args.work) if args.work else Path(f"{MOTIONS_QUICK_DIR if args.quick else MOTIONS_DIR}-s{args.seed}")
    command = " ".join(["aprebot", "train", "motions", *(["--quick"] if args.quick else []), "--seed", str(args.seed)])
    command += _config_words(args)

    def progress(done: int, total: int, wall_s: float) -> None:
        print(f"  bins {done}/{total}  {wall_s:6.0f} s", file=sys.stderr, flush=True)

    card = measure_motions(cfg, work_dir=work, out_path=out, command=command, progress=progress)
    if args.json:
        print(json.dumps(card))
    else:
        print(f"motion table: {len(card['candidates'])} motions x {card['bins']} entry bins in {card['wall_s']} s; "
              f"sha256 {card['sha256'][:12]}")
    return 0


def _cmd_reference_set(args) -> int:
    require_extras("train reference-set", "sim")
    from aprebot.core.skills import SKILLS
    from aprebot_sim.oracle.primitives import PrimitiveSetError, freeze_primitive_set, load_primitive_set

    skills = tuple((s, d) for s in SKILLS for d in ((1.0, -1.0) if s == "hop" else (1.0,)))
    try:
        path = freeze_primitive_set(args.name, skills=skills, description=args.description,
                                    command=f"aprebot train reference-set {args.name}")
        ps = load_primitive_set(str(path))
    except PrimitiveSetError as exc:
        raise UsageError(str(exc)) from None
    print(f"{path}: {len(ps)} primitives, sha256 {ps.sha256} (add it to aprebot_sim.oracle.primitives.KNOWN_SETS)")
    return 0


def _cmd_skills(args) -> int:
    from aprebot.robot.skill_tables import skill_params_path

    require_extras("train skills", "sim")
    workers = _seed_and_workers(args)
    from aprebot.train.settings import SkillTrainSettings
    from aprebot.train.skills import train_skills

    cfg = SkillTrainSettings.from_config(load_cfg(args), quick=args.quick, seed=args.seed, workers=workers)
    if args.quick:
        out = Path(args.out) if args.out else Path(SKILLS_QUICK_DIR) / "skills.json"
        run_dir = Path(args.run_dir) if args.run_dir else Path(SKILLS_QUICK_DIR) / f"state-s{args.seed}"
    else:
        out = Path(args.out) if args.out else skill_params_path()
        run_dir = Path(args.run_dir) if args.run_dir else Path(SKILLS_DIR + f"-s{args.seed}")
    command = " ".join(["aprebot", "train", "skills", *(["--quick"] if args.quick else []), "--seed", str(args.seed),
                        "--workers", str(workers)]) + _config_words(args)
    res = train_skills(run_dir, cfg, model_path=out, command=command)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"wrote {out} and {out.with_suffix('.md')} in {res['wall_s'] / 60:.1f} min")
        for name, h in res["held_out"].items():
            print(f"  {name:8s} t_reach median {h['t_reach_s_median']} s, reached {h['reach_mean']}, "
                  f"falls {h['falls']}/{h['trials']}")
    return 0


def _cmd_reflex(args) -> int:
    import os

    from aprebot.decision.reflex.learned import builtin_reflex_path

    require_extras("train reflex", "sim", "eval", "train")
    cfg_app, _ = resolve(args, tree=False)
    _seed_and_workers(args)
    from aprebot.train.reflex.ppo import train_reflex
    from aprebot.train.settings import ReflexEnvSettings, ReflexTrainSettings

    base = ReflexTrainSettings.from_config(cfg_app, quick=args.quick, seed=args.seed,
                                           **({} if args.quick else {"n_envs": os.cpu_count() or 1}))
    cfg = _run_budget(args, base)
    out, run_dir, command = _ppo_run(args, "reflex", REFLEX_QUICK_DIR, REFLEX_DIR, builtin_reflex_path())
    command += _config_words(args)
    if args.teacher:
        return _distill_reflex(args, cfg_app, out, run_dir, command)
    card = train_reflex(run_dir, cfg, model_path=out, env_cfg=ReflexEnvSettings.from_config(cfg_app),
                        command=command, say=_say)
    if args.json:
        print(json.dumps(card))
    else:
        h = card["held_out"]
        print(f"wrote {out}, {out.with_suffix('.md')} and {out.stem}_curve.png: {card['steps']} steps in "
              f"{card['wall_s'] / 60:.1f} min; held-out dodge rate learned {h['learned']['dodge_rate']:.3f} "
              f"(falls {h['learned']['falls']}), analytic {h['analytic_sidestep']['dodge_rate']:.3f}")
    return 0


def _distill_reflex(args, cfg_app, out: Path, run_dir: Path, command: str) -> int:
    """``train reflex --teacher planned``: behaviour cloning of the planner (aprebot.train.reflex.distill)."""
    from aprebot.train.reflex.distill import distill_reflex
    from aprebot.train.settings import DistillSettings

    if args.teacher != "planned":
        raise UsageError(f"--teacher: only 'planned' can teach the chooser, found {args.teacher!r}")
    workers = args.envs if args.envs else 2
    cfg = DistillSettings.from_config(cfg_app, quick=args.quick, seed=args.seed,
                                      **({} if args.quick else {"workers": workers}))
    command = command.replace("aprebot train reflex", "aprebot train reflex --teacher planned", 1)
    card = distill_reflex(Path(str(run_dir) + "-distill"), cfg, model_path=out, config_files=args.config,
                          sets=args.sets, command=command, say=_say)
    if args.json:
        print(json.dumps(card))
    else:
        print(f"wrote {out} and its cards: {card['samples']} teacher samples, held-out choice accuracy "
              f"{card['validation']['choice_accuracy']:.3f}, {card['wall_s'] / 60:.1f} min")
    return 0


def _run_budget(args, base):
    """``base`` (PPO settings) with ``--minutes``, ``--steps`` and ``--envs`` applied (checked)."""
    import dataclasses

    changes = {}
    if args.minutes is not None:
        if not args.minutes > 0:
            raise UsageError(f"--minutes must be > 0, found {args.minutes}")
        changes["budget_s"] = 60.0 * args.minutes
    if args.steps is not None:
        if args.steps < 1:
            raise UsageError(f"--steps must be >= 1, found {args.steps}")
        changes["total_steps"] = args.steps
    if args.envs is not None:
        if args.envs < 1:
            raise UsageError(f"--envs must be >= 1, found {args.envs}")
        changes["n_envs"] = args.envs
    return dataclasses.replace(base, **changes)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _ppo_run(args, name: str, quick_dir: str, run_prefix: str, builtin: Path) -> tuple[Path, Path, str]:
    """(model file, checkpoint folder, canonical command line) of a PPO training run."""
    if args.quick:
        out = Path(args.out) if args.out else Path(quick_dir) / f"{name}.onnx"
        run_dir = Path(args.run_dir) if args.run_dir else Path(quick_dir) / f"run-s{args.seed}"
    else:
        out = Path(args.out) if args.out else builtin
        run_dir = Path(args.run_dir) if args.run_dir else Path(run_prefix + f"-s{args.seed}")
    parts = ["aprebot", "train", name, *(["--quick"] if args.quick else []), "--seed", str(args.seed)]
    parts += [x for k, v in (("--minutes", args.minutes), ("--steps", args.steps), ("--envs", args.envs))
              if v is not None for x in (k, str(v))]
    return out, run_dir, " ".join(parts)


def _cmd_omni(args) -> int:
    import os

    from aprebot.methods.omni import builtin_omni_path

    require_extras("train omni", "sim", "eval", "train")
    _seed_and_workers(args)
    from aprebot.train.omni.ppo import train_omni
    from aprebot.train.settings import OmniEnvSettings, OmniTrainSettings, ReflexEnvSettings

    cfg_app = load_cfg(args)
    base = OmniTrainSettings.from_config(cfg_app, quick=args.quick, seed=args.seed,
                                         **({} if args.quick else {"n_envs": os.cpu_count() or 1}))
    cfg = _run_budget(args, base)
    out, run_dir, command = _ppo_run(args, "omni", OMNI_QUICK_DIR, OMNI_DIR, builtin_omni_path())
    env_changes = {}
    if args.distractors is not None:
        if not 0.0 <= args.distractors < 1.0:
            raise UsageError(f"--distractors must be in [0, 1), found {args.distractors}")
        env_changes["distractor_fraction"] = args.distractors
        command += f" --distractors {args.distractors:g}"
    command += _config_words(args)
    env_cfg = OmniEnvSettings.from_config(cfg_app, **env_changes)
    card = train_omni(run_dir, cfg, model_path=out, command=command, say=_say, env_cfg=env_cfg,
                      reflex=ReflexEnvSettings.from_config(cfg_app))
    if args.json:
        print(json.dumps(card))
    else:
        h = card["held_out"]
        print(f"wrote {out}, {out.with_suffix('.md')} and {out.stem}_curve.png: {card['steps']} steps in "
              f"{card['wall_s'] / 60:.1f} min; held-out dodge rate omni {h['omni']['dodge_rate']:.3f} "
              f"(falls {h['omni']['falls']}), standing still {h['stand_still']['dodge_rate']:.3f}")
    return 0


def _cmd_predictor(args) -> int:
    from aprebot.perception.predict.model import builtin_model_path

    require_extras("train predictor", "sim", "eval", "train")
    cfg, tree = resolve(args, tree=False)
    workers = _seed_and_workers(args)
    from aprebot.eval.perception.predictor import EVAL_DIR
    from aprebot.train.predictor import run as tp
    from aprebot.train.settings import PredictorRunSettings

    settings = PredictorRunSettings.from_config(cfg, quick=args.quick)
    if args.quick:
        out = Path(args.out) if args.out else Path(PREDICTOR_QUICK_DIR) / "predictor.onnx"
        data = Path(args.data) if args.data else Path(PREDICTOR_QUICK_DIR) / f"data-s{args.seed}"
    else:
        out = Path(args.out) if args.out else builtin_model_path()
        data = Path(args.data) if args.data else Path(PREDICTOR_DATA_DIR) / f"train-s{args.seed}"
    parts = ["aprebot", "train", "predictor", *(["--quick"] if args.quick else []), "--seed", str(args.seed)]
    say = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    card = tp.train_predictor(out=out, data_dir=data, eval_dir=EVAL_DIR, run=settings, seed=args.seed, config=cfg,
                              config_files=args.config, sets=args.sets, tree=tree, workers=workers,
                              command=" ".join(parts) + _config_words(args), progress=say)
    if args.json:
        print(json.dumps(card))
    else:
        j, md = tp.card_paths(out)
        print(f"wrote {out} ({card['parameters']} parameters), {j} and {md}; {card['data']['samples']} samples, "
              f"trained {card['train_seconds'] / 60:.1f} min, {card['wall_seconds'] / 60:.1f} min in all")
    return 0


def _cmd_predictor_rollout(args) -> int:
    from aprebot.perception.predict.model import PredictorModelError, builtin_model_path

    require_extras("train predictor-rollout", "train")
    from aprebot.train.predictor.rollout_graph import write_rollout_graph

    model = Path(args.model) if args.model else builtin_model_path()
    if not model.is_file():
        raise UsageError(f"--model {model}: no such file")
    try:
        card = write_rollout_graph(model, args.out)
    except (PredictorModelError, ValueError, RuntimeError) as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
    diff = card.get("max_diff_m")
    print(f"wrote {Path(args.out) if args.out else model.with_name(card['model'])} ({card['file_bytes']} bytes) "
          f"and its card" + (f"; within {diff:.3g} m of the step-by-step rollout" if diff is not None else ""))
    return 0


def _cmd_detector(args) -> int:
    from aprebot.perception.camera.detector import DetectorError

    # rendering needs the simulator; training (not --eval-only) torch as well
    require_extras("train detector", "sim", *(() if args.eval_only else ("train",)))
    cfg, _ = resolve(args, tree=False)
    for name, value, low in (("--images", args.images, 1), ("--val-images", args.val_images, 1),
                             ("--epochs", args.epochs, 1), ("--seed", args.seed, 0)):
        if value is not None and value < low:
            raise UsageError(f"{name} must be >= {low}, found {value}")
    if args.model and not args.eval_only:
        raise UsageError("--model goes with --eval-only (training writes --out)")
    workers = _seed_and_workers(args)
    try:
        return _train_detector(args, cfg, workers)
    except DetectorError as exc:
        raise UsageError(str(exc)) from None


def _train_detector(args, cfg, workers: int) -> int:
    from aprebot.train import detector as dt
    from aprebot.eval.missions.trial import render_detector_data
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
    from aprebot.train.settings import DetectorTrainSettings

    settings = DetectorTrainSettings.from_config(cfg, seed=args.seed,
                                                 **({} if args.epochs is None else {"epochs": args.epochs}))
    data_info = {"train": {k: train_info[k] for k in ("folder", "images", "rendered", "seconds")},
                 "val": {k: val_info[k] for k in ("folder", "images", "rendered", "seconds")},
                 "generator": train_info["meta"]["generator"]}
    card = dt.train_detector(train, val, out, settings=settings, command=_detector_command(args, settings.epochs),
                             data_info=data_info, progress=say, nms_iou=cfg.detector.nms_iou)
    if args.json:
        print(json.dumps(card))
    else:
        print(dt.format_score(card["evaluation"]))
        print(dt.format_latency(card["latency_one_core"]))
        print(f"wrote {out} ({card['file_bytes'] / 1e6:.2f} MB, {card['parameters']} parameters) and "
              f"{dt.model_card_path(out)}; trained {card['train_seconds'] / 60:.1f} min")
    return 0


HANDLERS = {"train": cmd_train}
