"""The ``aprebot`` command: exit codes (0 ok, 2 invalid input, 1 internal error), messages, output."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import aprebot.eval.rehearsal.demo  # noqa: F401  imported before any capture: demo output must still follow sys.stdout
from aprebot.cli.main import main
from aprebot.eval.rehearsal.scripted import SCENARIOS
from aprebot.decision.tree.registry import REGISTRY, node_spec

REPO = Path(__file__).resolve().parents[1]
TREES = sorted((REPO / "trees").glob("*.yaml"))
SCRIPT = Path(sys.executable).parent / "aprebot"


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text).lstrip("\n"), encoding="utf-8")
    return p


def line_col(path: Path, needle: str) -> tuple[int, int]:
    """1-based line and column of the first occurrence of ``needle`` in the file."""
    for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if needle in line:
            return i, line.index(needle) + 1
    raise AssertionError(f"{needle!r} not in {path}")


def console(*argv, cwd, stdin: str | None = None) -> subprocess.CompletedProcess:
    assert SCRIPT.is_file(), f"{SCRIPT} missing: run `pip install -e . --no-deps` in the checkout"
    return subprocess.run([str(SCRIPT), *map(str, argv)], cwd=cwd, input=stdin, capture_output=True,
                          text=True, timeout=60)


BROKEN_TREE = """
    root:
      type: Sequence
      name: Top
      children:
        - type: ReadPerceptionn
          name: Read
        - type: YawRateSaturation
          name: Yaw limit
          max_rate_rad_s: -1.0
          child:
            type: Scan
            name: Scan
            gain: 3
"""


# ------------------------------------------------------------------------------ tree validate


def test_validate_all_shipped_trees(run_cli):
    rc, out, err = run_cli("tree", "validate", *TREES)
    assert rc == 0, err
    assert out.splitlines() == [f"{t}: ok" for t in TREES]
    assert err == ""


def test_validate_broken_tree_reports_every_problem_at_file_line_col(tmp_path, run_cli):
    bad = write(tmp_path, "broken.yaml", BROKEN_TREE)
    rc, out, err = run_cli("tree", "validate", bad)
    assert rc == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 3, err
    for line in lines:
        assert re.match(rf"^{re.escape(str(bad))}:\d+:\d+: ", line), line
    ln, col = line_col(bad, "ReadPerceptionn")
    assert any(m.startswith(f"{bad}:{ln}:{col}: ") and "unknown node type 'ReadPerceptionn'" in m
               and "did you mean 'ReadPerception'" in m for m in lines), err
    ln, col = line_col(bad, "-1.0")
    assert any(m.startswith(f"{bad}:{ln}:{col}: ") and "max_rate_rad_s" in m and "-1" in m for m in lines), err
    ln, col = line_col(bad, "gain")
    assert any(m.startswith(f"{bad}:{ln}:{col}: ") and "unknown parameter 'gain'" in m for m in lines), err
    assert "Traceback" not in err


def test_validate_unknown_config_key_in_tree(tmp_path, run_cli):
    bad = write(tmp_path, "cfgkey.yaml", """
        root:
          type: YawRateSaturation
          max_rate_rad_s: $reorient.max_yaw_rate
          child:
            type: Scan
    """)
    rc, _, err = run_cli("tree", "validate", bad)
    assert rc == 2
    ln, col = line_col(bad, "$reorient")
    assert f"{bad}:{ln}:{col}: " in err
    assert "unknown config key 'reorient.max_yaw_rate'" in err


def test_validate_many_files_one_broken(tmp_path, run_cli):
    bad = write(tmp_path, "broken.yaml", BROKEN_TREE)
    good = TREES[0]
    rc, out, err = run_cli("tree", "validate", good, bad, TREES[-1])
    assert rc == 2
    assert out.splitlines() == [f"{good}: ok", f"{TREES[-1]}: ok"]
    assert str(bad) in err and str(good) not in err
    assert f"{bad}: ok" not in out


def test_validate_honours_set(run_cli):
    """A tree reading $reflex.policy is re-checked against the overridden value, at that parameter."""
    tree = REPO / "trees" / "aprebot.yaml"
    rc, _, err = run_cli("tree", "validate", tree, "--set", "reflex.policy=nope")
    assert rc == 2
    ln, col = line_col(tree, "$reflex.policy")
    assert f"{tree}:{ln}:{col}: " in err
    assert "unknown reflex policy 'nope'" in err and "analytic_sidestep" in err
    assert "Traceback" not in err


# ------------------------------------------------------------------------------ tree types / show


def test_tree_types_lists_every_type_with_its_params(run_cli):
    rc, out, err = run_cli("tree", "types")
    assert rc == 0, err
    node_spec("Subtree")  # imports the built-in node modules
    blocks = {}
    for block in out.strip().split("\n\n"):
        head = block.splitlines()[0]
        blocks[head.split()[0]] = block
    assert set(REGISTRY) | {"Subtree"} <= set(blocks)
    for name in ("ReadPerception", "ThreatAssessment", "Reorient", "Track", "Scan", "BetaBlend",
                 "YawRateSaturation", "Sequence", "Selector", "Parallel"):
        assert name in blocks
    for name, spec in REGISTRY.items():
        block = blocks[name]
        assert f"({spec.kind}: " in block.splitlines()[0]
        for p in spec.params:
            unit = f" [{p.unit}]" if p.unit and p.unit != "-" else ""
            assert re.search(rf"^    {re.escape(p.name)}{re.escape(unit)}: ", block, re.M), (name, p.name)
        if not spec.params:
            assert "(no parameters)" in block
    assert "max_rate_rad_s [rad/s]: " in blocks["YawRateSaturation"]


def test_tree_show_reports_param_source_and_follows_set(run_cli):
    tree = REPO / "trees" / "aprebot.yaml"
    rc, out, _ = run_cli("tree", "show", tree)
    assert rc == 0
    assert re.search(r"max_rate_rad_s = 2\.0 rad/s  \(config \$reorient\.max_yaw_rate_rad_s, from .*default\.yaml:\d+:\d+\)", out)
    rc, out, _ = run_cli("tree", "show", tree, "--set", "reorient.max_yaw_rate_rad_s=0.75")
    assert rc == 0
    assert "max_rate_rad_s = 0.75 rad/s  (config $reorient.max_yaw_rate_rad_s, from --set reorient.max_yaw_rate_rad_s=0.75)" in out


def test_tree_show_broken_tree_is_exit_2(tmp_path, run_cli):
    bad = write(tmp_path, "broken.yaml", BROKEN_TREE)
    rc, out, err = run_cli("tree", "show", bad)
    assert rc == 2 and out == ""
    assert f"{bad}:" in err and "Traceback" not in err


# ------------------------------------------------------------------------------ config


SIM_MISSION = {"mission.recover_speed_m_s", "mission.recover_hold_s", "mission.video_fps"}


def test_config_show_prints_every_key_with_unit_and_source(run_cli, cfg):
    rc, out, err = run_cli("config", "show")
    assert rc == 0, err
    section = None
    seen = set()
    for line in out.splitlines():
        if m := re.match(r"^(\w+):$", line):
            section = m.group(1)
        elif m := re.match(r"^  (\w+): (.+?)\s+# \[([^\]]+)\] .+ \(from (.+)\)$", line):
            key = f"{section}.{m.group(1)}"
            assert m.group(3) == cfg.param(key).unit, key
            owner = next((w for w in ("sim", "train") if f"{w}.yaml" in cfg.source(key)), "default")
            assert owner == ("sim" if key.startswith(("sim.", "sim_dynamics.", "locomotion.", "feasibility.")) or key in SIM_MISSION
                             else "train" if key.startswith("train_") else "default"), key
            assert re.search(rf"{owner}\.yaml:\d+:\d+$", m.group(4)), line
            seen.add(key)
    assert seen == set(cfg.keys())
    assert re.search(r"^  max_yaw_rate_rad_s: 2\.0 +# \[rad/s\] ", out, re.M)


def test_config_show_set_is_reflected_with_its_source(run_cli):
    rc, out, err = run_cli("config", "show", "--set", "threat.alpha=0.3")
    assert rc == 0, err
    alpha = [ln for ln in out.splitlines() if ln.startswith("  alpha:")]
    assert len(alpha) == 1
    assert re.match(r"^  alpha: 0\.3 +# \[-\] .*\(from --set threat\.alpha=0\.3\)$", alpha[0]), alpha[0]
    gamma = next(ln for ln in out.splitlines() if ln.startswith("  gamma:"))
    assert "(from --set" not in gamma


def test_config_show_out_of_range_set_is_exit_2(run_cli):
    rc, out, err = run_cli("config", "show", "--set", "threat.alpha=2")
    assert rc == 2 and out == ""
    assert "threat.alpha" in err and "found 2" in err and "[0, 1]" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("sets, words", [
    (["threat.alpa=0.3"], ["threat.alpa", "threat.alpha"]),
    (["threat.alpha"], ["expected dotted.key=value"]),
    (["reorient.max_yaw_rate_rad_s=fast"], ["reorient.max_yaw_rate_rad_s", "'fast'"]),
])
def test_config_show_bad_set_is_exit_2(run_cli, sets, words):
    argv = ["config", "show"] + [a for s in sets for a in ("--set", s)]
    rc, _, err = run_cli(*argv)
    assert rc == 2
    for w in words:
        assert w in err
    assert "Traceback" not in err


def test_config_bad_overlay_is_exit_2_with_file_line_col(tmp_path, run_cli):
    ov = write(tmp_path, "mine.yaml", """
        threat:
          alpha: 0.4
          bogus: 1
        beta:
          threat_low: -1
    """)
    rc, out, err = run_cli("config", "show", "--config", ov)
    assert rc == 2 and out == ""
    lines = err.splitlines()
    ln, col = line_col(ov, "bogus")
    assert any(re.search(rf"mine\.yaml:{ln}:{col}: unknown key 'threat\.bogus'", m) for m in lines), err
    ln, col = line_col(ov, "-1")
    assert any(re.search(rf"mine\.yaml:{ln}:{col}: beta\.threat_low: .*found -1", m) for m in lines), err


def test_config_overlay_yaml_syntax_error(tmp_path, run_cli):
    ov = write(tmp_path, "syntax.yaml", "threat: [1\n")
    rc, _, err = run_cli("config", "show", "--config", ov)
    assert rc == 2
    assert re.search(r"syntax\.yaml:\d+:\d+: YAML error", err), err


def test_config_overlay_applies(tmp_path, run_cli):
    ov = write(tmp_path, "mine.yaml", "threat:\n  alpha: 0.25\n")
    rc, out, _ = run_cli("config", "show", "--config", ov)
    assert rc == 0
    alpha = next(ln for ln in out.splitlines() if ln.startswith("  alpha:"))
    assert re.match(r"^  alpha: 0\.25 .*\(from .*mine\.yaml:2:10\)$", alpha), alpha


def test_config_check(tmp_path, run_cli):
    good = write(tmp_path, "good.yaml", "threat:\n  alpha: 0.25\n")
    bad = write(tmp_path, "bad.yaml", "threat:\n  alpha: 7\n")
    rc, out, _ = run_cli("config", "check", good)
    assert rc == 0 and out.strip() == f"{good}: ok"
    rc, _, err = run_cli("config", "check", good, bad)
    assert rc == 2
    assert re.search(r"bad\.yaml:2:10: threat\.alpha: .*found 7", err), err


# ------------------------------------------------------------------------------ bench


@pytest.mark.integration
def test_bench_tick_json_console_script(tmp_path):
    """Run as a user would, from outside the checkout (a subprocess: the bench pins its process to one core)."""
    res = console("bench", "tick", "--ticks", "50", "--tracks", "5", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 1
    obj = json.loads(lines[0])
    assert isinstance(obj, dict)
    for key in ("median_ms", "p95_ms"):
        assert isinstance(obj[key], float), key
    assert obj["ticks"] == 50 and obj["lidar_tracks"] == 5
    assert set(obj["behaviours"]) <= {"scan", "reorient", "track", "retreat", "reflex"}
    assert sum(obj["behaviours"].values()) == 50


def test_bench_tick_bad_counts_are_exit_2(run_cli):
    rc, _, err = run_cli("bench", "tick", "--ticks", "0")
    assert rc == 2
    assert "--ticks" in err


@pytest.mark.integration
def test_bench_tick_zero_tracks(tmp_path):
    res = console("bench", "tick", "--ticks", "5", "--tracks", "0", "--json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["lidar_tracks"] == 0 and out["camera_tracks"] == 0 and out["behaviours"] == {"scan": 5}


# ------------------------------------------------------------------------------ demo


def test_demo_rear_walker_reorients(run_cli):
    rc, out, err = run_cli("demo", "--scenario", "rear_walker")
    assert rc == 0, err
    for t in TREES:
        assert f"tree {t.name}: ok" in out
    assert "rear_walker" in out
    timeline = next(ln for ln in out.splitlines() if "@" in ln and "->" in ln)
    # the walker starts behind the robot, outside the camera: the robot first turns toward it
    assert timeline.strip().startswith("reorient@0.00s")
    assert json.loads(out.strip().splitlines()[-1]) == {"trees_ok": len(TREES), "scenarios": 1}


def test_demo_unknown_scenario_is_exit_2(run_cli):
    rc, _, err = run_cli("demo", "--scenario", "moonwalk")
    assert rc == 2
    assert "moonwalk" in err and "rear_walker" in err


@pytest.mark.integration
def test_demo_write_ticks_then_replay(tmp_path, run_cli):
    out_dir = tmp_path / "ticks"
    rc, out, err = run_cli("demo", "--write-ticks", out_dir)
    assert rc == 0, err
    files = sorted(out_dir.glob("*.jsonl"))
    assert [f.stem for f in files] == sorted(SCENARIOS)
    timelines = {}
    for name, line in zip(re.findall(r"^  (\w+) {2,}", out, re.M), re.findall(r"^ {18}(\S.*?); ", out, re.M)):
        timelines[name] = line
    assert set(timelines) == set(SCENARIOS)
    tree = REPO / "trees" / "aprebot.yaml"
    for f in files:
        n_in = sum(1 for ln in f.read_text(encoding="utf-8").splitlines() if ln.strip())
        rc, rout, rerr = run_cli("tree", "replay", "--tree", tree, "--ticks", f)
        assert rc == 0, rerr
        decisions = [json.loads(ln) for ln in rout.splitlines()]
        assert len(decisions) == n_in > 0
        # replaying the rehearsal's frames reproduces the closed loop's behaviour timeline
        changes = []
        for d in decisions:
            if not changes or changes[-1][0] != d["behaviour"]:
                changes.append((d["behaviour"], d["t"]))
        assert " -> ".join(f"{b}@{t:.2f}s" for b, t in changes) == timelines[f.stem], f.stem


def test_demo_write_ticks_onto_a_file_is_exit_2(tmp_path, run_cli):
    blocker = tmp_path / "taken"
    blocker.write_text("x", encoding="utf-8")
    rc, _, err = run_cli("demo", "--scenario", "empty", "--write-ticks", blocker)
    assert rc == 2
    assert "--write-ticks" in err and str(blocker) in err
    assert "internal error" not in err and "Traceback" not in err


# ------------------------------------------------------------------------------ missing files


@pytest.mark.parametrize("argv", [
    ["tree", "validate", "{missing}"],
    ["tree", "show", "{missing}"],
    ["tree", "replay", "--tree", "{missing}", "--ticks", str(REPO / "tests" / "data" / "ticks" / "empty.jsonl")],
    ["bench", "tick", "--tree", "{missing}", "--ticks", "5"],
    ["demo", "--tree", "{missing}", "--scenario", "empty"],
], ids=lambda a: " ".join(a[:2]))
def test_missing_tree_file_is_exit_2_with_a_clear_message(tmp_path, run_cli, argv):
    missing = tmp_path / "no_such_tree.yaml"
    rc, _, err = run_cli(*[a.format(missing=missing) for a in argv])
    assert rc == 2
    assert f"{missing}: file not found" in err
    assert "Traceback" not in err and "internal error" not in err


def test_missing_ticks_file_is_exit_2(tmp_path, run_cli):
    rc, _, err = run_cli("tree", "replay", "--tree", TREES[0], "--ticks", tmp_path / "nope.jsonl")
    assert rc == 2
    assert f"{tmp_path / 'nope.jsonl'}: cannot read" in err
    assert "Traceback" not in err


def test_missing_config_overlay_is_exit_2(tmp_path, run_cli):
    rc, _, err = run_cli("config", "show", "--config", tmp_path / "nope.yaml")
    assert rc == 2
    assert "nope.yaml" in err and "not found" in err


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["tree"])
    assert info.value.code == 2
    assert "usage:" in capsys.readouterr().err


# ------------------------------------------------------------------------------ as a user runs it


@pytest.mark.integration
def test_console_script_validates_and_reports_broken_tree(tmp_path):
    bad = write(tmp_path, "broken.yaml", BROKEN_TREE)
    ok = console("tree", "validate", *TREES, cwd=tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.splitlines() == [f"{t}: ok" for t in TREES]
    res = console("tree", "validate", "broken.yaml", TREES[0], cwd=tmp_path)
    assert res.returncode == 2
    assert res.stdout.strip() == f"{TREES[0]}: ok"
    ln, col = line_col(bad, "ReadPerceptionn")
    assert f"broken.yaml:{ln}:{col}: unknown node type 'ReadPerceptionn'" in res.stderr
    assert "Traceback" not in res.stderr


# ---------------------------------------------------------------- commands that need an extra


@pytest.fixture
def without(monkeypatch):
    """Make distributions look uninstalled to the extras check."""
    import importlib.metadata

    real = importlib.metadata.distribution

    def hide(*names):
        def distribution(name):
            if name in names:
                raise importlib.metadata.PackageNotFoundError(name)
            return real(name)

        monkeypatch.setattr(importlib.metadata, "distribution", distribution)

    return hide


@pytest.mark.parametrize("argv, hidden, needs", [
    (["run", "--no-plot"], ("mujoco",), "aprebot[sim]"),
    (["run"], ("matplotlib",), "aprebot[eval]"),
    (["eval", "--suite", "quick", "--trials", "1"], ("motmetrics",), "aprebot[eval]"),
    (["eval-perception", "--suite", "quick", "--trials", "1"], ("mujoco", "motmetrics"), "aprebot[sim,eval]"),
    (["bench", "sim"], ("mujoco-lidar",), "aprebot[sim]"),
    (["train", "detector"], ("torch",), "aprebot[train]"),
    (["train", "detector", "--eval-only"], ("mujoco",), "aprebot[sim]"),
])
def test_a_command_whose_extra_is_missing_says_which_in_one_line(run_cli, without, argv, hidden, needs):
    without(*hidden)
    rc, out, err = run_cli(*argv)
    assert rc == 2 and out == "" and err.count("\n") == 1, err
    assert f"pip install '{needs}'" in err and "not installed" in err and hidden[0] in err


def test_train_eval_only_does_not_need_torch(run_cli, without, tmp_path):
    without("torch", "onnx")
    rc, out, err = run_cli("train", "detector", "--eval-only", "--model", tmp_path / "none.onnx")
    assert rc == 2 and "aprebot[" not in err and "none.onnx" in err, err


def test_sigterm_and_ctrl_c_exit_codes(monkeypatch):
    """A mission stopped by SIGTERM exits 143 (128 + 15), one stopped by Ctrl-C 130."""
    import aprebot.cli.main as cli_main
    from aprebot.robot.mission import MissionTerminated

    def handler(exc):
        def run(args):
            raise exc
        return run

    for exc, rc in ((MissionTerminated(None), 143), (KeyboardInterrupt(), 130)):
        monkeypatch.setattr(cli_main.missions, "HANDLERS", {**cli_main.missions.HANDLERS, "run": handler(exc)})
        assert cli_main.main(["run"]) == rc
