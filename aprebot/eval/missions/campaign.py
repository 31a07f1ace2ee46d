"""``aprebot eval``: N seeded trials of a suite in parallel processes, resumable.

Each finished trial is appended to ``OUT/results.jsonl`` at once (one JSON object per line), so
a campaign that is interrupted resumes where it stopped: trials already in the file are not run
again. On resume every row is checked (:func:`read_rows`: a JSON object, an integer index >= 0,
one result per trial; an ``eval`` row's types and finite metrics, :func:`check_trial_row`): a bad
row is named (``FILE:LINE: problem``), left in the file, and its trial runs again — the file is
machine-written, so a bad row is damage, and re-running one seeded trial mends it without
editing the file by hand. ``OUT/campaign.json`` records what the campaign is (suite, seed,
perception, tree and config fingerprints); resuming into a folder that holds a different
campaign, or whose ``campaign.json`` cannot be read, is refused.
A trial that crashes the simulator is recorded with its ``error`` and retried on resume; it is
not counted as a failure of the robot.

With ``feasibility`` (delays, s: ``aprebot eval --feasibility 0,0.1,0.2``) every trial also runs
the dodgeability oracle (:mod:`aprebot_sim.oracle.feasibility`); its reference set's name and sha256 and
the delays are part of the campaign's identity, each row carries its ``feasibility`` entry, and
``OUT/feasibility.jsonl`` (rewritten at the end, one row per trial) gathers them.

With ``dynamics`` (a spec's text: ``aprebot eval --dynamics friction=0.4``,
:mod:`aprebot_sim.world.dynamics`) every trial runs the perturbed robot; its canonical text is
part of the campaign's identity (only then: a campaign without one keeps the identity it always
had, as does the config's ``sim_dynamics`` section at its nominal values), and each row and
``trial.json`` record ``dynamics`` and ``dynamics_values``.

The campaign machinery (identity check, resumable JSONL file, process pool) is shared with
``aprebot eval-perception`` (:mod:`aprebot.eval.perception.tracks`): :func:`campaign_identity`,
:func:`open_campaign`, :func:`read_results`, :func:`pending_trials`, :func:`run_jobs` and
:func:`worker_config`.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import math
import multiprocessing
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from aprebot.eval.missions.metrics import summarize, summarize_feasibility

__all__ = ["CampaignError", "run_campaign", "read_results", "read_rows", "check_trial_row", "campaign_identity", "oracle_identity",
           "open_campaign", "pending_trials", "run_jobs", "shared_workers", "trials_per_min", "worker_config"]


class CampaignError(Exception):
    """The campaign cannot start (unknown suite, a different campaign in the folder, ...)."""


def _fingerprint(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def _tree_fingerprint(path: str) -> str:
    """The tree file's fingerprint, and with it those of the files it ``extends`` (a change to
    the shipped tree changes an ablation that extends it): the tree file's own alone when it
    extends none, as before ``extends`` existed."""
    from aprebot.record.writer import extended_tree_files

    based = extended_tree_files(path)
    if not based:
        return _fingerprint(path)
    text = Path(path).read_bytes() + b"".join(f"\0{k}\0{v}".encode() for k, v in sorted(based.items()))
    return hashlib.sha256(text).hexdigest()[:16]


#: The config section of the simulated robot's dynamics (aprebot_sim.world.dynamics.DYNAMICS_SECTION).
_DYNAMICS_SECTION = "sim_dynamics"


def _mission_config(config) -> dict:
    """The config a trial runs with: every section but the training commands' (``train.yaml``),
    which no trial reads and which are present only where the [train] extra is installed, and
    but ``sim_dynamics`` at its defaults (nothing perturbed: the identity every campaign had
    before the section existed)."""
    from aprebot.config.schema import SCHEMA

    out = {s: v for s, v in config.to_dict().items()
           if s not in SCHEMA or any(f != "train.yaml" for f in SCHEMA[s].files.values())}
    section = SCHEMA.get(_DYNAMICS_SECTION)
    if section is not None and out.get(_DYNAMICS_SECTION) == {k: p.default for k, p in section.params.items()}:
        del out[_DYNAMICS_SECTION]
    return out


def read_results(path: Path, check_row=None) -> tuple[dict[int, dict], int]:
    """{trial index: result} from a results file, and the count of lines not used (unreadable,
    invalid or duplicate: see :func:`read_rows`)."""
    done, problems = read_rows(path, check_row)
    return done, len(problems)


#: How many of a results file's problems are printed one by one (the rest are counted).
_SHOWN_PROBLEMS = 10


def read_rows(path: Path, check_row=None) -> tuple[dict[int, dict], list[str]]:
    """{trial index: row} of a results file, and one ``FILE:LINE: problem`` line per line not used.

    A line is unused when it is not a JSON object (a write cut short by an interruption), when
    its ``index`` is not an integer >= 0, when ``check_row(row)`` (non-error rows only) returns a
    problem, or when it repeats a trial that already has a result (the first result is kept: the
    one the campaign reported when it ran). An ``error`` row is replaced by a later row for its
    trial (the retry). The file is never rewritten: an unused line stays where it is, and the
    trial it named runs again unless another line holds a valid result for it."""
    done: dict[int, dict] = {}
    first_line: dict[int, int] = {}
    problems: list[str] = []
    if not path.exists():
        return done, problems
    with open(path, encoding="utf-8", errors="replace") as f:
        for n, line in enumerate(f, start=1):
            if not line.strip():
                continue
            where = f"{path}:{n}"
            try:
                row = json.loads(line)
            except (ValueError, RecursionError):
                problems.append(f"{where}: not a whole JSON object (a write cut short?)")
                continue
            problem = _row_problem(row, check_row)
            if problem:
                problems.append(f"{where}: {problem}")
                continue
            index = row["index"]
            old = done.get(index)
            if old is not None and "error" not in old:
                problems.append(f"{where}: a second row for trial {index} (its result is at line "
                                f"{first_line[index]}); ignored")
                continue
            done[index] = row
            first_line[index] = n
    return done, problems


def _row_problem(row, check_row) -> str | None:
    """What is wrong with a decoded results row (None: nothing)."""
    if not isinstance(row, dict):
        return f"a row must be a JSON object, found {_show(row)}"
    index = row.get("index")
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        return f"'index' must be an integer >= 0, found {_show(index)}"
    if "error" in row:
        return None if isinstance(row["error"], str) else f"'error' must be a string, found {_show(row['error'])}"
    return check_row(row) if check_row is not None else None


def _show(value) -> str:
    text = json.dumps(value) if _jsonable(value) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _jsonable(value) -> bool:
    try:
        json.dumps(value, allow_nan=True)
        return True
    except (TypeError, ValueError, RecursionError):
        return False


#: The fields of an ``eval`` trial's row (:func:`aprebot.eval.missions.metrics.compute_metrics`) and what
#: each must be: required booleans, optional booleans, optional finite numbers (None: not reached).
_TRIAL_BOOLS = ("success", "collision", "fell")
_TRIAL_OPTIONAL_BOOLS = ("recovered", "late_trigger")
_TRIAL_NUMBERS = ("d_min_m", "clearance_m", "tnl", "energy_j", "t_trig_s", "t_closest_s", "t_recover_s",
                  "ttc_trig_s")


def check_trial_row(row: dict, *, feasibility: bool = False) -> str | None:
    """The first problem of an ``eval`` trial row (types, finite metrics, its ``feasibility``
    entry when there is one, or when ``feasibility`` asks for one), or None."""
    for key in _TRIAL_BOOLS:
        if not isinstance(row.get(key), bool):
            return f"trial {row['index']}: '{key}' must be true or false, found {_show(row.get(key))}"
    for key in _TRIAL_OPTIONAL_BOOLS:
        if row.get(key) is not None and not isinstance(row[key], bool):
            return f"trial {row['index']}: '{key}' must be true, false or null, found {_show(row[key])}"
    for key in _TRIAL_NUMBERS:
        v = row.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            return f"trial {row['index']}: '{key}' must be a finite number or null, found {_show(v)}"
    if not isinstance(row.get("direction"), str):
        return f"trial {row['index']}: 'direction' must be a string, found {_show(row.get('direction'))}"
    if row.get("scenario") is not None and not isinstance(row["scenario"], str):
        return f"trial {row['index']}: 'scenario' must be a string, found {_show(row['scenario'])}"
    if feasibility or "feasibility" in row:
        return _feasibility_problem(row)
    return None


#: What a trial's result means at one delay (:func:`aprebot_sim.oracle.feasibility.outcome`).
FEASIBILITY_OUTCOMES = ("won", "not_dodgeable", "wrong_choice", "execution")


def _feasibility_problem(row: dict) -> str | None:
    """The first problem of a row's ``feasibility`` entry (the summary reads these fields)."""
    f = row.get("feasibility")
    where = f"trial {row['index']}: 'feasibility'"
    if not isinstance(f, dict):
        return f"{where} must be an object, found {_show(f)}"
    if not isinstance(f.get("primitives"), str) or not isinstance(f.get("applicable"), bool):
        return f"{where} needs a string 'primitives' and a boolean 'applicable'"
    delays = f.get("delays")
    if not isinstance(delays, dict) or not delays:
        return f"{where}: 'delays' must be a non-empty object, found {_show(delays)}"
    for key, d in delays.items():
        if not isinstance(d, dict) or not isinstance(d.get("dodgeable"), bool):
            return f"{where}: delay {key}: 'dodgeable' must be true or false, found {_show(d)}"
        if not isinstance(d.get("by"), list) or not all(isinstance(n, str) for n in d["by"]):
            return f"{where}: delay {key}: 'by' must be a list of primitive names, found {_show(d.get('by'))}"
        if d.get("outcome") not in FEASIBILITY_OUTCOMES:
            return f"{where}: delay {key}: 'outcome' must be one of {', '.join(FEASIBILITY_OUTCOMES)}, " \
                   f"found {_show(d.get('outcome'))}"
        v = d.get("best_clearance_m")
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            return f"{where}: delay {key}: 'best_clearance_m' must be a finite number or null, found {_show(v)}"
    return None


# Worker state: built once per process (controller trees leak py_trees blackboard clients).
_WORKER: dict = {}


def _init_worker(config_files, sets, quiet: bool, config=None) -> None:
    """Set up a process that runs trials: its config (``config`` when in this process, else
    reloaded from the same files and sets: a Config does not cross a process boundary)."""
    from aprebot.config import load_config
    from aprebot.core.log import configure_logging

    cfg = config if config is not None else load_config(config_files, sets)
    configure_logging(level="error" if quiet else cfg.logging.level, json=cfg.logging.json)
    _WORKER["config"] = cfg
    _WORKER.setdefault("configs", {})[(tuple(config_files), tuple(sets))] = cfg


def _run_shared(run, config_files, sets, job: dict) -> dict:
    """``run(job)`` in a worker of a shared pool (:func:`shared_workers`), with the config of
    ``config_files`` and ``sets`` as :func:`worker_config` (loaded once per worker and kept: the
    campaigns that share the pool may each have their own)."""
    cfg = _WORKER.get("configs", {}).get((tuple(config_files), tuple(sets)))
    if cfg is None:
        _init_worker(config_files, sets, quiet=True)
    else:
        _WORKER["config"] = cfg
    return run(job)


#: The pool of :func:`shared_workers` while its block runs: ``workers`` and, once started, ``pool``.
_SHARED: dict = {}


@contextlib.contextmanager
def shared_workers(workers: int):
    """Within this block, the local campaigns run with ``workers`` > 1 processes share one pool of
    them (started by the first), so each worker process starts, imports and builds what it keeps
    between trials once for all the campaigns (the rows of ``aprebot paper``), not once per
    campaign. Each job brings its campaign's config files and sets. The pool is shut down when the
    block ends; a pool broken by a dead worker is replaced by the next campaign."""
    _SHARED.clear()
    _SHARED["workers"] = int(workers)
    try:
        yield
    finally:
        pool = _SHARED.pop("pool", None)
        _SHARED.clear()
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _worker_context():
    """The start method of trial workers: a clean process (forkserver, else spawn), never forked
    from this one: a process that has rendered (an EGL context, the renderer's threads) hangs its
    forked children as soon as they render, which every trial with a camera does."""
    methods = multiprocessing.get_all_start_methods()
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def worker_config():
    """The config of this trial-running process (set up by the pool's initializer, or by
    :func:`run_jobs` itself with one worker)."""
    return _WORKER["config"]


def _run_one(job: dict) -> dict:
    from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial

    index = job["index"]
    try:
        trial = load_trial(None, job["suite"], job["base_seed"], index)
        out = Path(job["out"]) / "trials" / f"{index:04d}"
        feasibility = job.get("feasibility")
        options = TrialOptions(tree=job["tree"], perception=job["perception"], out_dir=str(out),
                               plot=False, log_ticks=job["keep_logs"], method=job.get("method", "aprebot"),
                               faults=job.get("faults"), dynamics=job.get("dynamics"),
                               feasibility=None if feasibility is None else tuple(feasibility))
        metrics = run_trial(trial, _WORKER["config"], options)
        return {"index": index, **metrics}
    except Exception as exc:  # noqa: BLE001 — recorded, reported and retried on resume
        return {"index": index, "error": f"{type(exc).__name__}: {exc}",
                "trace": traceback.format_exc(limit=4)}


def oracle_identity(config, delays_s) -> dict:
    """The dodgeability oracle's part of a campaign's identity: its delays (s, sorted, unique)
    and its reference set's name and sha256 (:func:`aprebot.eval.missions.trial.feasibility_set`;
    a set that cannot be used raises)."""
    from aprebot.eval.missions.trial import feasibility_set

    name, sha = feasibility_set(config)
    return {"delays_s": sorted({float(d) for d in delays_s}), "primitives": name, "set_sha256": sha[:16]}


def run_campaign(*, suite: str, trials: int, base_seed: int, workers: int, perception: str | None, tree: str,
                 config, config_files=(), sets=(), out_dir: str, keep_logs: bool = False,
                 stream=None, method: str = "aprebot", faults: str | None = None, ray: str | None = None,
                 feasibility=None, dynamics: str | None = None) -> dict:
    """Run (or resume) the campaign; return :func:`aprebot.eval.missions.metrics.summarize` of all its
    trials. ``method`` is the controller (:mod:`aprebot.methods`), ``faults`` a fault spec's
    text (:class:`aprebot_sim.sensors.faults.FaultSpec`), ``ray`` a Ray address ('local' starts one
    here) to run the trials on instead of ``workers`` local processes; ``feasibility`` the
    dodgeability oracle's delays (s; None: off), which adds ``feasibility`` to the summary
    (:func:`aprebot.eval.missions.metrics.summarize_feasibility`) and writes ``OUT/feasibility.jsonl``;
    ``dynamics`` a dynamics perturbation's text (:class:`aprebot_sim.world.dynamics.DynamicsSpec`;
    None or '': none), part of the identity when it changes anything."""
    from aprebot.methods import method_perception

    stream = stream or sys.stderr
    perception = method_perception(method, perception)
    faults = _fault_text(faults)
    dynamics = _dynamics_text(dynamics)  # a bad spec fails before any folder is made
    extra = {} if dynamics is None else {"dynamics": dynamics}
    if feasibility is not None:
        feasibility = sorted({float(d) for d in feasibility})
        extra["feasibility"] = oracle_identity(config, feasibility)  # a bad set fails before any folder is made
    identity = campaign_identity(suite=suite, base_seed=base_seed, perception=perception, tree=tree,
                                 config=config, method=method, faults=faults, **extra)
    out = open_campaign(out_dir, identity)
    results_path = out / "results.jsonl"
    check = check_trial_row if feasibility is None else functools.partial(check_trial_row, feasibility=True)
    done, todo = pending_trials(results_path, trials, stream, check_row=check)
    jobs = [{"index": i, "suite": suite, "base_seed": base_seed, "perception": perception,
             "tree": str(tree), "out": str(out), "keep_logs": keep_logs, "method": method,
             "faults": faults, **({"dynamics": dynamics} if dynamics is not None else {}),
             **({"feasibility": feasibility} if feasibility is not None else {})} for i in todo]
    if jobs:
        run_jobs(jobs, workers, config, config_files, sets, results_path, done, trials, stream, ray=ray)
    rows = [done[i] for i in range(trials) if i in done]
    errors = [r for r in rows if "error" in r]
    summary = summarize([r for r in rows if "error" not in r])
    if feasibility is not None:
        ok = [r for r in rows if "error" not in r]
        _write_feasibility(out / "feasibility.jsonl", ok)
        summary["feasibility"] = summarize_feasibility(ok, primitives=extra["feasibility"]["primitives"],
                                                       delays_s=feasibility)
    summary["errors"] = len(errors)
    summary["not_run"] = trials - len(rows)
    for r in errors:
        print(f"trial {r['index']}: {r['error']}", file=stream)
    return summary


#: The fields of a trial's row copied into ``feasibility.jsonl`` beside its ``feasibility`` entry.
_FEASIBILITY_ROW = ("index", "scenario", "seed", "direction", "success", "collision", "fell")


def _write_feasibility(path: Path, rows: list[dict]) -> None:
    """``feasibility.jsonl``: per trial (index order) its identity, outcome and oracle entry;
    written whole (to a temporary file, then renamed), since it is derived from results.jsonl."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        for r in sorted(rows, key=lambda r: r["index"]):
            if "feasibility" in r:
                f.write(json.dumps({**{k: r.get(k) for k in _FEASIBILITY_ROW}, "feasibility": r["feasibility"]}) + "\n")
    tmp.replace(path)


def _fault_text(faults) -> str | None:
    """The canonical text of a fault spec (checked: a bad one raises FaultSpecError), or None."""
    from aprebot.eval.missions.trial import parse_faults

    spec = parse_faults(faults)
    return spec.to_text() if spec else None


def _dynamics_text(dynamics) -> str | None:
    """The canonical text of a dynamics spec (checked: a bad one raises DynamicsSpecError), or None."""
    from aprebot.eval.missions.trial import parse_dynamics

    spec = parse_dynamics(dynamics)
    return spec.to_text() if spec else None


def campaign_identity(*, suite: str, base_seed: int, perception: str, tree: str, config, dynamics: str | None = None,
                      **extra) -> dict:
    """What a campaign is (``campaign.json``): suite, base seed, perception mode, tree and config
    fingerprints, the dynamics spec's canonical text when it changes anything (``dynamics``:
    otherwise the key is absent, the identity as before), and any ``extra`` keys. Checks the
    suite, the mode and the dynamics spec first, so that a typo fails before any folder is made
    or process started."""
    from aprebot.eval.missions.trial import load_trial
    from aprebot.perception.modes import check_mode

    from aprebot.methods import check_method

    dynamics = _dynamics_text(dynamics)
    if dynamics is not None:
        extra["dynamics"] = dynamics
    load_trial(None, suite, base_seed, 0)  # an unknown suite fails here
    method = check_method(extra.get("method", "aprebot"))
    if method.factory is None:
        check_mode(perception)
    if method.fingerprint is not None:  # a learned method: its model is part of what the campaign is
        extra["method_sha256"] = method.fingerprint(config)
    return {"suite": suite, "base_seed": base_seed, "perception": perception,
            "tree": Path(tree).name, "tree_sha256": _tree_fingerprint(tree),
            "config_sha256": hashlib.sha256(json.dumps(_mission_config(config), sort_keys=True).encode())
            .hexdigest()[:16], **extra}


def open_campaign(out_dir: str | Path, identity: dict) -> Path:
    """The campaign folder, made if need be, with ``campaign.json`` holding ``identity``; a
    folder that holds a different campaign is refused (:class:`CampaignError`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "campaign.json"
    if meta.exists():
        old = _read_identity(meta, out)
        if old != identity:
            keys = set(identity) | (set(old) if isinstance(old, dict) else set())
            diff = sorted(k for k in keys if not isinstance(old, dict) or old.get(k) != identity.get(k))
            raise CampaignError(f"{out}: holds a different campaign (differs in {', '.join(diff)}); "
                                f"use another --out or remove {meta}")
    else:
        meta.write_text(json.dumps(identity, indent=2) + "\n")
    return out


def _read_identity(meta: Path, out: Path) -> dict:
    """The identity a folder's ``campaign.json`` holds; CampaignError (one line) when it cannot
    be read: without it, the results in the folder cannot be told to be this campaign's."""
    why = None
    try:
        with open(meta, "rb") as f:
            raw = f.read(1 << 20)
        old = json.loads(raw.decode("utf-8"))
        if not isinstance(old, dict):
            why = f"a JSON {type(old).__name__}, not an object"
    except OSError as exc:
        why = exc.strerror or str(exc)
    except (ValueError, RecursionError) as exc:
        why = f"not valid JSON: {str(exc)[:80]}" if not isinstance(exc, UnicodeDecodeError) else "not UTF-8 text"
    if why is not None:
        raise CampaignError(f"{meta}: unreadable ({why}); it records which campaign {out} holds, so its results "
                            "cannot be resumed: restore it, or use another --out")
    return old


def pending_trials(results_path: Path, trials: int, stream, check_row=None) -> tuple[dict[int, dict], list[int]]:
    """The trials already in the file, and the indices still to run (missing, errored, or whose
    row was unreadable or invalid: each such line is named on ``stream``, and left in the file)."""
    done, problems = read_rows(results_path, check_row)
    for line in problems[:_SHOWN_PROBLEMS]:
        print(line, file=stream)
    if problems:
        more = len(problems) - _SHOWN_PROBLEMS
        print(f"{results_path}: {len(problems)} unreadable line(s) ignored"
              + (f" ({more} more not shown)" if more > 0 else "") + "; a trial without a valid row runs again",
              file=stream)
    beyond = sorted(i for i in done if i >= trials)
    if beyond:
        print(f"{results_path}: {len(beyond)} row(s) for trials beyond --trials {trials} (from {beyond[0]}) "
              "are not part of this summary", file=stream)
    todo = [i for i in range(trials) if i not in done or "error" in done[i]]
    if len(todo) < trials:
        print(f"resuming: {trials - len(todo)} of {trials} trials already in {results_path}", file=stream)
    return done, todo


def _eval_line(row: dict, done: dict) -> str:
    n_ok = sum(1 for r in done.values() if r.get("success"))
    state = "ERROR" if "error" in row else ("ok" if row.get("success") else "FAIL")
    return (f"trial {row['index']:3d} {row.get('scenario', '?'):18s} {row.get('direction', '?'):5s} "
            f"{state:5s}  ASR so far {n_ok}/{len(done)}")


def trials_per_min(n: int, wall_s: float) -> str:
    """``n`` trials finished in ``wall_s`` seconds as a rate, e.g. '4.2 trials/min'."""
    return f"{60.0 * n / max(wall_s, 1e-9):.1f} trials/min"


def run_jobs(jobs, workers, config, config_files, sets, results_path, done, trials, stream, *,
             run=None, describe=None, ray: str | None = None) -> None:
    """Run ``jobs`` (dicts with an ``index``) with ``run(job) -> row`` (default: an ``eval``
    trial; a module-level function, since the process pool pickles it by name) in ``workers``
    processes — or, with ``ray`` (an address, or 'local'), as Ray tasks
    (:func:`aprebot.eval.missions.ray_jobs.run_on_ray`) — appending each row to ``results_path`` as it
    finishes and to ``done``, with a progress line on ``stream``: the count done, ``describe(row,
    done)`` and the rate of this run (trials finished per minute of wall time since it started)."""
    run = run or _run_one  # looked up now, not at import: tests replace it
    describe = describe or _eval_line
    config_files, sets = list(config_files), list(sets)
    shared = not ray and workers > 1 and _SHARED.get("workers") == workers
    workers = max(1, min(workers, len(jobs)))
    if results_path.exists() and results_path.stat().st_size:
        with open(results_path, "rb") as f:
            f.seek(-1, 2)
            cut_short = f.read(1) != b"\n"
        if cut_short:  # an interrupted write left half a line: end it, so the next line is whole
            with open(results_path, "a", encoding="utf-8") as f:
                f.write("\n")
    t_start, finished = time.monotonic(), [0]
    with open(results_path, "a", encoding="utf-8") as f:
        def record(row: dict) -> None:
            f.write(json.dumps(row) + "\n")
            f.flush()
            done[row["index"]] = row
            finished[0] += 1
            rate = trials_per_min(finished[0], time.monotonic() - t_start)
            print(f"  [{len(done):3d}/{trials}] {describe(row, done)}  {rate}", file=stream, flush=True)

        if ray:
            from aprebot.eval.missions.ray_jobs import RayCampaignError, run_on_ray

            try:  # ray_jobs does not import this module (no cycle): it is handed the initializer
                run_on_ray(ray, jobs, run, config_files, sets, record, stream, workers=workers, init=_init_worker)
            except RayCampaignError as exc:
                raise CampaignError(str(exc)) from None
            return
        if shared:
            if "pool" not in _SHARED:
                _SHARED["pool"] = ProcessPoolExecutor(_SHARED["workers"], mp_context=_worker_context())
            futures = [_SHARED["pool"].submit(_run_shared, run, config_files, sets, job) for job in jobs]
            if not _collect(futures, record, stream):
                _SHARED.pop("pool").shutdown(wait=False, cancel_futures=True)  # the next campaign starts another
            return
        if workers == 1:
            _init_worker(config_files, sets, quiet=True, config=config)
            for job in jobs:
                record(run(job))
            return
        with ProcessPoolExecutor(workers, mp_context=_worker_context(), initializer=_init_worker,
                                 initargs=(config_files, sets, True)) as pool:
            _collect([pool.submit(run, job) for job in jobs], record, stream)


def _collect(futures, record, stream) -> bool:
    """``record`` each future's row as it finishes; False when a worker died (killed, out of
    memory), which breaks the pool instead of hanging it: what finished is already on disk, the
    rest is cancelled and named, and the same command resumes with it."""
    try:
        for fut in as_completed(futures):
            record(fut.result())
    except BrokenProcessPool:
        for fut in futures:
            fut.cancel()
        print(f"a worker process died: {len(futures) - sum(f.done() and not f.exception() for f in futures)} "
              f"trial(s) not run; run the same command again to resume", file=stream, flush=True)
        return False
    return True
