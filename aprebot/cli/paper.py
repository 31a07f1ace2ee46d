"""``aprebot paper``: the paper's Table I (methods) and Table II (ablations) with paired tests,
the sensor-fault table and the dynamics section, run in the simulator as resumable campaigns
(:mod:`aprebot.eval.paper.tables`; the [sim] and [eval] extras). Everything runs by default;
``--only`` picks rows or sections."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from aprebot.cli.common import WORKERS_HELP, UsageError, add_config_args, clear_errors, default_workers, resolve
from aprebot.cli.missions import add_results_arg, check_results, config_tag, write_results

__all__ = ["add_parser", "HANDLERS"]

# the row names are aprebot.eval.paper.rows.row_names() (not imported here: the parser stays light)
_ROWS_HELP = ("raycast, fapp, omni, aprebot_paper, aprebot, privileged (Table I); no_prediction, no_reorient, "
              "no_threat, full (Table II; full is the aprebot campaign); faults (the sensor-fault table); dynamics "
              "(the dynamics section)")


def add_parser(sub) -> None:
    p = sub.add_parser("paper", help="run the paper's Table I (methods) and Table II (ablations) with paired tests, "
                                     "the sensor faults and the dynamics perturbations in the simulator, resumably, "
                                     "and write them with figures")
    p.add_argument("--suite", default="paper", metavar="S", help="scenario suite (default paper)")
    p.add_argument("--trials", type=int, default=100, metavar="N", help="trials per row: 0 .. N-1 (default 100)")
    p.add_argument("--seed", type=int, default=1000, help="base seed: trial i uses seed+i (default 1000)")
    p.add_argument("--workers", type=int, default=None, metavar="W",
                   help=f"parallel processes per campaign ({WORKERS_HELP})")
    p.add_argument("--ray", metavar="ADDRESS", help="run the trials as Ray tasks on the cluster at ADDRESS "
                   "('local': start one on this machine with --workers CPUs; needs aprebot[ray])")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/paper-<suite>-x<trials>-s<seed>); "
                                                "each row's campaign is OUT/<row>/")
    p.add_argument("--json", action="store_true", help="print the tables, paired tests, targets, faults and dynamics "
                                                       "as one JSON object")
    p.add_argument("--fault-trials", type=int, default=36, metavar="N",
                   help="trials per sensor-fault campaign (aprebot and fapp under each fault alone and all at once, "
                        "against their Table I campaign's same trials): the first N of the suite and seed (default 36)")
    p.add_argument("--dynamics-trials", type=int, default=36, metavar="N",
                   help="trials per dynamics campaign (aprebot and fapp under each perturbation of the simulated "
                        "robot alone and all at once, against their Table I campaign's same trials): the first N of "
                        "the suite and seed (default 36)")
    p.add_argument("--only", action="append", default=[], metavar="ROW",
                   help=f"run only this row (repeatable; the others are read from OUT when there): {_ROWS_HELP}")
    add_config_args(p)
    add_results_arg(p)


def _check(args) -> tuple[int, tuple[str, ...]]:
    """The worker count and the ``--only`` rows, checked (bad ones: one line, exit 2)."""
    from aprebot.eval.paper.rows import row_names

    for name in ("trials", "fault_trials", "dynamics_trials"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be >= 1, found {getattr(args, name)}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, found {args.seed}")
    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, found {workers}")
    unknown = [r for r in args.only if r not in row_names()]
    if unknown:
        raise UsageError(f"--only {unknown[0]}: no such row; rows: {', '.join(row_names())}")
    return workers, tuple(dict.fromkeys(args.only))


@clear_errors("sim", "eval")
def cmd_paper(args) -> int:
    from aprebot.eval.paper.render import PAGES
    from aprebot.eval.paper.tables import PaperOptions, json_view, run_paper
    from aprebot.eval.missions.trial import scenario_catalog

    resolve(args, tree=False)  # the user's --config and --set, checked once (each row loads its own)
    workers, only = _check(args)
    check_results(args)
    scenario_catalog().load_suite(args.suite)  # an unknown suite: one line, before any folder is made
    out = Path(args.out or Path("runs") / f"paper-{args.suite}-x{args.trials}-s{args.seed}")
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder")
    opts = PaperOptions(suite=args.suite, trials=args.trials, seed=args.seed, workers=workers, out=out, ray=args.ray,
                        only=only, fault_trials=args.fault_trials, dynamics_trials=args.dynamics_trials,
                        config_files=tuple(args.config), sets=tuple(args.sets), stream=sys.stderr)
    result = run_paper(opts)
    if args.json:
        print(json.dumps(json_view(result)))
    else:
        for name in PAGES:
            if name in result["files"]:
                print((out / name).read_text(encoding="utf-8"))
        print(result["ordering"]["line"])
        print(f"wrote {out}/: {', '.join(result['files'])} (total {result['wall_s']['total']:.1f} s)")
    from aprebot.eval.results import ResultsFileError, paper_markdown, update_readme

    faults = result["faults"] is not None
    dynamics = result["dynamics"] is not None
    key = (f"paper {args.suite} s{args.seed} x{args.trials}" + (f" faults x{args.fault_trials}" if faults else "")
           + (f" dynamics x{args.dynamics_trials}" if dynamics else "")
           + "".join(f" only={r}" for r in only) + config_tag(args))
    title = (f"paper: {args.suite} x{args.trials} (seed {args.seed})" + (f", faults x{args.fault_trials}" if faults
                                                                          else "")
             + (f", dynamics x{args.dynamics_trials}" if dynamics else ""))
    write_results(args, key, title, lambda: paper_markdown(out, result))
    if args.results:
        try:
            readme = update_readme(args.results)
        except (ResultsFileError, OSError) as exc:  # the section is written: say why the README is not
            print(f"--results: README headline not updated: {exc}", file=sys.stderr)
        else:
            if readme is not None:
                print(f"--results: the headline of {readme} drawn from {args.results}", file=sys.stderr)
    return result["exit_code"]


HANDLERS = {"paper": cmd_paper}
