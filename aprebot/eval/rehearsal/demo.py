"""``aprebot demo``: validate the shipped trees, then rehearse scripted scenarios in closed loop.

A check that needs no simulator: it shows, per scenario, the sequence of behaviours
the tree chose, when each began, and the closest approach, for a point robot that executes
the commands exactly (:mod:`aprebot.eval.rehearsal.scripted`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from aprebot.decision.controller import Controller
from aprebot.paths import trees_dir
from aprebot.eval.rehearsal.scripted import SCENARIOS, Rehearsal, write_jsonl
from aprebot.decision.tree.loader import check_tree

__all__ = ["run_demo", "timeline"]


def timeline(steps) -> list[tuple[str, float]]:
    """(behaviour, start time s) for each change of behaviour."""
    out: list[tuple[str, float]] = []
    for s in steps:
        if not out or out[-1][0] != s.decision.behaviour:
            out.append((s.decision.behaviour, s.decision.t))
    return out


def run_demo(config, tree: str, scenarios: list[str], write_ticks: str | None, out=None) -> int:
    out = sys.stdout if out is None else out  # looked up per call, so redirection of stdout holds
    trees = sorted(trees_dir().glob("*.yaml"))
    bad = 0
    for f in trees:
        problems = check_tree(f, config)
        print(f"tree {f.name}: {'ok' if not problems else 'BROKEN'}", file=out)
        for m in problems:
            print("  " + m, file=out)
        bad += bool(problems)
    if bad:
        return 2
    names = scenarios or list(SCENARIOS)
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown:
        print(f"unknown scenario(s) {', '.join(unknown)}; known: {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
    if write_ticks:
        try:
            Path(write_ticks).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            print(f"--write-ticks {write_ticks}: cannot create the folder: {exc.strerror}", file=sys.stderr)
            return 2
    print(f"\nrehearsing {len(names)} scripted scenario(s) with {tree} (point robot, no simulator):", file=out)
    for name in names:
        desc, make, duration = SCENARIOS[name]
        steps = Rehearsal(make()).run(Controller(tree, config), duration)
        changes = timeline(steps)
        closest = min((min(s.clearance_m.values()) for s in steps if s.clearance_m), default=None)
        line = " -> ".join(f"{b}@{t:.2f}s" for b, t in changes)
        near = "no obstacle" if closest is None else f"closest {closest:.2f} m"
        peak = max(s.decision.beta for s in steps)
        print(f"  {name:15s} {desc}\n  {'':15s} {line}; {near}; peak beta {peak:.2f}", file=out)
        if write_ticks:
            write_jsonl(steps, Path(write_ticks) / f"{name}.jsonl")
    if write_ticks:
        print(f"\nreplay input written to {write_ticks}/ (try: aprebot tree replay --tree {tree} "
              f"--ticks {write_ticks}/{names[0]}.jsonl)", file=out)
    print(json.dumps({"trees_ok": len(trees), "scenarios": len(names)}), file=out)
    return 0
