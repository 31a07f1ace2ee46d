"""When the host dies: a bridge process (a Go2Robot driving the loopback stand-in) is killed with
SIGKILL — no zero command, no StopMove, no damping — and the stand-in's simulated Go2 does what
docs/go2.md ("When the host dies") says a Go2 does: in sport mode it walks the last Move for
``SPORT_MOVE_TIMEOUT_S`` (1 s, simulated) and then stands; at low level the servos keep the last
LowCmd's targets and gains (no timeout, no damping) and a robot standing on the walking policy
stays on its legs, stiffly.

One stand-in (low level, which serves the sport service too) on ``lo`` in the test process's
domain (tests/test_go2_bridge.py's; one DDS domain per process); each test starts its own bridge
subprocess. The sport test runs first: once a LowCmd arrived the stand-in's legs follow the
LowCmds, not the sport mode's velocity (its displacement checks then do not apply).

Without the SDK binding the module skips locally; under CI=true (which installs it) it fails."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from testkit import on_ci

if not on_ci():
    pytest.importorskip("cyclonedds")
    pytest.importorskip("unitree_sdk2py")

from test_go2_bridge import DOMAIN, heading_displacement  # noqa: E402
from test_go2_lowlevel import LOW, standin  # noqa: E402,F401 — standin: the module-scoped low-level stand-in

#: The bridge process: a Go2Robot on the stand-in, live, sending (vx, 0, 0) every control tick
#: until it is killed; it prints "driving" once it is (at low level: once the policy walks).
BRIDGE = r"""
import sys, time
from aprebot.config import load_config
from aprebot.core.frames import VelocityCommand
from aprebot.core.log import configure_logging
from aprebot.robot.go2.bridge import Go2Robot

configure_logging("error")
domain, vx, sets = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
robot = Go2Robot(load_config(sets=sets), interface="lo", domain_id=domain, dry_run=False)
t_end = time.monotonic() + 20.0
while robot.odometry() is None or (robot.mode == "lowlevel" and robot.stats()["lowlevel_phase"] != "walk"):
    if time.monotonic() > t_end:
        print("never ready", robot.stats(), flush=True)
        sys.exit(3)
    robot.send(VelocityCommand())
    robot.wait_tick()
print("driving", flush=True)
while True:
    robot.send(VelocityCommand(vx, 0.0, 0.0))
    robot.wait_tick()
"""


def start_bridge(vx: float, *sets: str) -> subprocess.Popen:
    """A bridge subprocess driving the stand-in at ``vx`` m/s, once it printed "driving"."""
    proc = subprocess.Popen([sys.executable, "-c", BRIDGE, str(DOMAIN), str(vx), *sets], stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines = []
    while not lines or lines[-1].strip() != "driving":
        line = proc.stdout.readline()
        if not line:
            proc.kill()
            pytest.fail(f"the bridge process did not start: {lines!r}")
        lines.append(line)
    return proc


def sigkill(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=10) == -signal.SIGKILL


def statuses_for(standin, seconds: float) -> list[dict]:
    """Every distinct status the stand-in publishes over ``seconds`` (s, wall clock)."""
    out, t_end = [], time.monotonic() + seconds
    while time.monotonic() < t_end:
        s = standin.status()
        if not out or s["t_s"] > out[-1]["t_s"]:
            out.append(s)
        time.sleep(0.02)
    return out


@pytest.mark.integration
def test_sport_mode_walks_the_last_move_for_its_timeout_then_stands(standin):
    from aprebot_sim.tools.go2_standin import SPORT_MOVE_TIMEOUT_S

    proc = start_bridge(0.4)
    try:
        time.sleep(1.0)  # walking at 0.4 m/s
        before = standin.fresh_status()
        assert before["velocity"][0] == pytest.approx(0.4, abs=0.05) and before["move_age_s"] < 0.2
    finally:
        sigkill(proc)
    seen = statuses_for(standin, 2.2)[1:]  # the first may be older than the kill
    moves = seen[0]["moves"]
    assert all(s["moves"] == moves for s in seen[1:])  # nothing more arrives
    held = [s for s in seen if s["move_age_s"] < SPORT_MOVE_TIMEOUT_S - 0.05]
    stood = [s for s in seen if s["move_age_s"] > SPORT_MOVE_TIMEOUT_S + 0.05]
    assert held and stood, [(s["move_age_s"], s["velocity"]) for s in seen]
    assert all(s["velocity"][0] == pytest.approx(0.4, abs=0.05) for s in held)  # the last Move, held
    assert all(s["velocity"] == [0.0, 0.0, 0.0] for s in stood)  # then the sport mode stands
    assert stood[-1]["move_timeouts"] == before["move_timeouts"] + 1
    if before["lowcmds"] == 0:  # the sport mode's walking policy owns the legs
        fwd, _ = heading_displacement(held[0], stood[0])
        assert fwd > 0.08, fwd  # it walked on after the kill ...
        late = [s for s in stood if s["move_age_s"] > SPORT_MOVE_TIMEOUT_S + 0.5]
        assert late and np.hypot(*np.subtract(late[-1]["p"][:2], late[0]["p"][:2])) < 0.06  # ... then stood
        assert late[-1]["p"][2] > 0.22


@pytest.mark.integration
def test_lowlevel_servos_hold_the_last_lowcmd_after_the_kill(standin):
    proc = start_bridge(0.0, *LOW)  # standing on the walking policy
    try:
        time.sleep(0.8)
        before = standin.fresh_status()
        assert before["lowcmds"] > 0 and before["kp"] == [pytest.approx(20.0)] * 12
        assert before["lowcmd_age_s"] < 0.2
    finally:
        sigkill(proc)
    seen = statuses_for(standin, 1.8)[1:]  # the first may be older than the kill
    last = seen[1]  # the next may still see a LowCmd in flight
    assert all(s["lowcmds"] == last["lowcmds"] for s in seen[2:])  # nothing more arrives
    assert seen[-1]["lowcmd_age_s"] > 1.2  # the servos have had no command for over a second ...
    for s in seen[2:]:  # ... and keep its targets and walking gains: no timeout, no damping
        assert s["kp"] == [pytest.approx(20.0)] * 12 and s["kd"] == [pytest.approx(0.5)] * 12
        assert s["q"] == last["q"]
    # still on its legs, stiffly: damping would have sunk the base to ~0.09 m by now (a held
    # stand pose keeps 0.23 m; the policy's last targets may be mid-step and tip it a little)
    assert seen[-1]["p"][2] > 0.12, [round(s["p"][2], 3) for s in seen]
