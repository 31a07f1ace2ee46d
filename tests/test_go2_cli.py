"""The Go2 command line (aprebot/cli/robot.py): live needs intent (``--live``; without it a dry
run), a live run names the interface and the mode before anything is sent, ``--duration`` and
``go2 skill``'s options are one-line usage errors, a bridge fault exits 1 and is recorded,
``go2 skill`` plays one skill under the gate (dry or live) and says why the gate refused one,
``CYCLONEDDS_URI`` reaches the bridge's DDS participant, and the robot commands import no
simulator.

The end-to-end tests run against the loopback stand-in in its low level (which serves the sport
service too) on ``lo`` in the test process's domain (tests/test_go2_bridge.py's).

Without the SDK binding the module skips locally; under CI=true (which installs it) it fails."""

import argparse
import json
import math
import os
import subprocess
import sys
import textwrap

import pytest

from testkit import on_ci

if not on_ci():
    pytest.importorskip("cyclonedds")
    pytest.importorskip("unitree_sdk2py")

from aprebot.cli import robot as cli  # noqa: E402
from aprebot.cli.common import UsageError  # noqa: E402
from aprebot.cli.main import main  # noqa: E402
from test_go2_bridge import DOMAIN  # noqa: E402
from test_go2_lowlevel import standin  # noqa: E402,F401 — the module-scoped low-level stand-in

#: The stand-in's rt/lowstate comes at 50 Hz on shared cores (tests/test_go2_lowlevel.py's LOW,
#: without go2.mode: `go2 skill` turns a default mode into lowlevel itself).
LOW_TIMING = ("--set", "go2.lowcmd_rate_hz=50", "--set", "go2.lowstate_stale_s=0.3", "--set", "go2.stand_ramp_s=0.6")


def aprebot(capsys, *args) -> tuple[int, str, str]:
    """``aprebot ARGS`` in this process: (exit code, stdout, stderr)."""
    try:
        rc = main(list(args))
    except SystemExit as exc:  # argparse
        rc = exc.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line_usage_error(rc: int, err: str, *needles: str) -> None:
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert rc == 2 and "internal error" not in err and "Traceback" not in err, err
    assert any(all(n in ln for n in needles) for ln in lines), err


# -- usage errors (no robot needed: each is refused before DDS starts) ---------------------------

def test_live_and_dry_run_together_is_a_usage_error(capsys):
    for command in (["run"], ["skill", "crouch"]):
        rc, _, err = aprebot(capsys, "go2", *command, "--live", "--dry-run")
        one_line_usage_error(rc, err, "--live", "--dry-run")


def test_live_is_refused_against_a_dry_run_config(capsys):
    rc, _, err = aprebot(capsys, "go2", "run", "--live", "--set", "go2.dry_run=true")
    one_line_usage_error(rc, err, "--live", "go2.dry_run", "--set go2.dry_run=true")


@pytest.mark.parametrize("value", ["inf", "nan", "-1", "0"])
def test_duration_must_be_a_finite_positive_number(capsys, value):
    rc, _, err = aprebot(capsys, "go2", "run", "--duration", value)
    one_line_usage_error(rc, err, "--duration", "finite", str(float(value)))


@pytest.mark.integration
def test_skill_options_are_checked_with_one_line_each(capsys):
    rc, _, err = aprebot(capsys, "go2", "skill", "hopp")
    one_line_usage_error(rc, err, "unknown skill 'hopp'", "did you mean 'hop'?", "crouch")
    for value in ("0", "1.5", "nan", "-0.2"):
        rc, _, err = aprebot(capsys, "go2", "skill", "hop", "--intensity", value)
        one_line_usage_error(rc, err, "--intensity", "(0, 1]")
    rc, _, err = aprebot(capsys, "go2", "skill", "jump", "--stand", "inf")
    one_line_usage_error(rc, err, "--stand", "finite")
    rc, _, err = aprebot(capsys, "go2", "skill", "crouch", "--set", "go2.mode=sport")
    one_line_usage_error(rc, err, "go2.mode", "'sport'", "--set go2.mode=sport", "lowlevel")
    rc, _, err = aprebot(capsys, "go2", "skill", "hop", "--direction", "up")  # argparse's own
    assert rc == 2 and "Traceback" not in err


def test_skill_turns_a_default_mode_into_the_low_level():
    from aprebot.config import load_config

    assert cli._lowlevel_config(load_config()).go2.mode == "lowlevel"
    cfg = load_config(sets=["go2.mode=lowlevel"])
    assert cli._lowlevel_config(cfg) is cfg
    assert cli.DEFAULT_SKILL_INTENSITY == pytest.approx(0.3)
    cmd = cli._skill_command(argparse.Namespace(name="hop", intensity=0.3, direction="right"))
    assert cmd.direction == -1.0 and cmd.intensity == 0.3


def test_the_gate_answer_comes_from_the_bridge_counters():
    base = {"skills_started": 0, "skills_refused": 0, "gate_rejected": 2, "gate_reasons": {"stale_odometry": 2},
            "lowlevel_phase": "walk"}
    assert cli._gate_answer(base, dict(base)) == (None, [])
    assert cli._gate_answer(base, {**base, "skills_started": 1}) == (True, [])
    other = {**base, "gate_rejected": 3, "gate_reasons": {"stale_odometry": 3}}
    assert cli._gate_answer(base, other) == (None, [])  # a velocity rejection is no answer about the skill
    fence = {**base, "skills_refused": 1, "gate_rejected": 4, "gate_reasons": {"stale_odometry": 3, "skill:fence": 1}}
    assert cli._gate_answer(base, fence) == (False, ["skill:fence"])
    assert cli._gate_answer(base, {**base, "skills_refused": 1, "lowlevel_phase": "ramp"}) == \
        (False, ["refused by the low level in phase 'ramp'"])


def test_cyclonedds_uri_errors_are_usage_errors(monkeypatch, tmp_path, cfg):
    args = argparse.Namespace(interface="lo", domain=DOMAIN)
    monkeypatch.setenv("CYCLONEDDS_URI", f"file://{tmp_path}/missing.xml")
    with pytest.raises(UsageError, match=r"missing\.xml: No such file"):
        cli._init_dds(args, cfg)
    other = tmp_path / "eth9.xml"
    other.write_text('<CycloneDDS><Domain><General><Interfaces><NetworkInterface name="eth9"/></Interfaces>'
                     '</General></Domain></CycloneDDS>')
    monkeypatch.setenv("CYCLONEDDS_URI", f"file://{other}")
    with pytest.raises(UsageError, match=r"binds DDS to eth9, but the robot's interface is lo"):
        cli._init_dds(args, cfg)


@pytest.mark.integration
def test_cyclonedds_uri_reaches_the_participant(tmp_path):
    """In a process of its own (DDS starts once per process): a file without interfaces is
    layered over the SDK's binding to --interface (its AllowMulticast and peers apply, its trace
    file is written), and a configuration Cyclone DDS refuses is a usage error."""
    log = tmp_path / "cdds.log"
    cfg = tmp_path / "link.xml"
    cfg.write_text(f"""<CycloneDDS><Domain Id="any"><General><AllowMulticast>false</AllowMulticast></General>
        <Discovery><ParticipantIndex>auto</ParticipantIndex><Peers><Peer address="localhost"/></Peers></Discovery>
        <Tracing><Verbosity>config</Verbosity><OutputFile>{log}</OutputFile></Tracing></Domain></CycloneDDS>""")
    probe = textwrap.dedent("""
        import argparse, sys
        from aprebot.cli import robot as cli
        from aprebot.cli.common import UsageError
        from aprebot.config import load_config
        try:
            cli._init_dds(argparse.Namespace(interface="lo", domain=int(sys.argv[1])), load_config())
            print("started")
        except UsageError as exc:
            print("usage:", exc)
        """)
    env = {**os.environ, "CYCLONEDDS_URI": f"file://{cfg}"}
    proc = subprocess.run([sys.executable, "-c", probe, str((DOMAIN + 50) % 230)], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.stdout.strip().endswith("started"), proc.stdout + proc.stderr
    trace = log.read_text()
    assert "Domain/General/AllowMulticast/#text: false" in trace
    assert "Peer[@Address]: localhost" in trace and "NetworkInterface[@name]: lo" in trace
    env["CYCLONEDDS_URI"] = ("<CycloneDDS><Domain><General><NoSuchOption>1</NoSuchOption></General></Domain>"
                             "</CycloneDDS>")
    proc = subprocess.run([sys.executable, "-c", probe, str((DOMAIN + 51) % 230)], env=env, capture_output=True,
                          text=True, timeout=60)
    assert "usage: CYCLONEDDS_URI" in proc.stdout and "refused this configuration" in proc.stdout, proc.stdout


@pytest.mark.integration
def test_the_robot_commands_import_no_simulator():
    probe = textwrap.dedent("""
        import sys
        from aprebot.cli.main import _parser
        from aprebot.cli import robot
        import aprebot.robot.go2.bridge, aprebot.robot.go2.lowlevel
        _parser().parse_args(["go2", "skill", "hop"])
        print(sorted(m for m in ("aprebot_sim", "mujoco", "torch", "matplotlib") if m in sys.modules))
        """)
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout + proc.stderr


# -- against the stand-in -----------------------------------------------------------------------

def go2_run(capsys, tmp_path, *extra, level: str = "info") -> tuple[int, str, dict]:
    rc, _, err = aprebot(capsys, "--log-level", level, "go2", "run", "--interface", "lo", "--domain", str(DOMAIN),
                         "--duration", "1.0", "--perception", "lidar", "--out", str(tmp_path), *extra)
    summary = json.loads((tmp_path / "go2.json").read_text()) if (tmp_path / "go2.json").is_file() else {}
    return rc, err, summary


@pytest.mark.integration
def test_run_without_live_is_a_dry_run(standin, capsys, tmp_path):
    s0 = standin.fresh_status()
    rc, err, summary = go2_run(capsys, tmp_path, level="debug")
    assert rc == 0, err
    assert f"go2 run: DRY RUN on interface lo, domain {DOMAIN}, mode sport: nothing is sent" in err
    assert "dry_run_move" in err  # each Move it would send, at debug level
    assert summary["dry_run"] is True and summary["bridge"]["moves_sent"] == 0 and summary["fault"] is None
    assert summary["bridge"]["dry_run_moves"] > 0 and (summary["interface"], summary["mode"]) == ("lo", "sport")
    assert standin.fresh_status()["moves"] == s0["moves"]


@pytest.mark.integration
def test_a_live_run_names_interface_and_mode_before_it_sends(standin, capsys, tmp_path):
    s0 = standin.fresh_status()
    rc, err, summary = go2_run(capsys, tmp_path, "--live")
    assert rc == 0, err
    lines = err.splitlines()
    announce = next(i for i, ln in enumerate(lines) if ln.startswith("go2 run: LIVE"))
    assert (f"LIVE on interface lo, domain {DOMAIN}, mode sport: sport-mode Move/StopMove go to the robot"
            in lines[announce])
    logged = next(i for i, ln in enumerate(lines) if "go2_live" in ln)
    started = next(i for i, ln in enumerate(lines) if "go2_bridge_started" in ln)
    assert announce < started and logged < started  # named before the bridge (and its first command) exists
    assert summary["dry_run"] is False and summary["fault"] is None and summary["bridge"]["moves_sent"] > 0
    assert standin.fresh_status()["moves"] > s0["moves"]


@pytest.mark.integration
def test_a_bridge_fault_exits_1_and_is_recorded(standin, capsys, tmp_path):
    """A start outside the fence (a polygon far from the robot) refuses the run: a fault."""
    rc, err, summary = go2_run(capsys, tmp_path, "--set", "go2.geofence_polygon_xy_m=[50, 50, 51, 50, 51, 51]")
    assert rc == 1, err
    assert "go2: FAULT:" in err and "Traceback" not in err and "internal error" not in err
    assert summary["fault"] and summary["bridge"]["moves_sent"] == 0


def skill(capsys, tmp_path, *extra) -> tuple[int, str, str, dict]:
    rc, out, err = aprebot(capsys, "go2", "skill", "--interface", "lo", "--domain", str(DOMAIN), "--stand", "0.3",
                           "--out", str(tmp_path), *LOW_TIMING, *extra)
    return rc, out, err, json.loads((tmp_path / "skill.json").read_text())


@pytest.mark.integration
def test_skill_dry_run_plays_under_the_gate_and_sends_nothing(standin, capsys, tmp_path):
    s0 = standin.fresh_status()
    rc, out, err, outcome = skill(capsys, tmp_path, "crouch")
    assert rc == 0, err
    assert f"go2 skill: DRY RUN on interface lo, domain {DOMAIN}, mode lowlevel" in err
    assert "go2 skill crouch (intensity 0.3): accepted by the gate" in out and "DRY RUN: nothing sent" in out
    assert outcome["accepted"] is True and outcome["dry_run"] is True and outcome["mode"] == "lowlevel"
    assert outcome["played_s"] >= outcome["plan_s"] - 0.1 and outcome["bridge"]["skills_completed"] == 1
    assert outcome["bridge"]["lowcmds_sent"] == 0 and outcome["bridge"]["dry_run_lowcmds"] > 0
    assert standin.fresh_status()["lowcmds"] == s0["lowcmds"]


@pytest.mark.integration
def test_a_live_skill_the_gate_refuses_says_why_and_exits_1(standin, capsys, tmp_path):
    s0 = standin.fresh_status()
    rc, out, err, outcome = skill(capsys, tmp_path, "hop", "--intensity", "1", "--live",
                                  "--set", "go2.geofence_radius_m=0.6")
    assert rc == 1, err
    assert f"go2 skill: LIVE on interface lo, domain {DOMAIN}, mode lowlevel: rt/lowcmd joint targets" in err
    assert "go2 skill hop (intensity 1, left): not played: skill:fence" in err
    assert outcome["accepted"] is False and outcome["reasons"] == ["skill:fence"] and outcome["fault"] is None
    assert outcome["bridge"]["skills_started"] == 0 and outcome["bridge"]["lowcmds_sent"] > 0
    s1 = standin.fresh_status()
    assert s1["lowcmds"] > s0["lowcmds"] and s1["kp"] == [0.0] * 12  # it stood up, then closed on damping
    assert not math.isnan(s1["p"][2])
