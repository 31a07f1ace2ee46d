"""Closing the SDK's DDS channels (aprebot/robot/go2/channels.py): a subscriber closed while its
messages arrive never deletes its reader inside its own callback, so the process does not hang;
closing twice, closing None and closing a publisher are quiet.

Each stress runs in a subprocess with a bounded wait (a hang is a failure with the child's
stacks, from faulthandler, not a stalled suite), on ``lo`` in a domain of its own.

Without the SDK binding the module skips locally; under CI=true (which installs it) it fails."""

import os
import subprocess
import sys

import pytest

from testkit import on_ci

if not on_ci():
    pytest.importorskip("cyclonedds")
    pytest.importorskip("unitree_sdk2py")

#: A writer at ~2 kHz on a local topic and a subscriber opened and closed ``N`` times at random
#: moments; "plain" closes with the SDK's Close() alone, "guarded" with close_channel.
STRESS = r"""
import faulthandler, random, sys, threading, time
faulthandler.dump_traceback_later(float(sys.argv[3]), exit=True)
from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelPublisher, ChannelSubscriber
from unitree_sdk2py.idl.std_msgs.msg.dds_ import String_
from aprebot.robot.go2.channels import close_channel

mode, n = sys.argv[1], int(sys.argv[2])
ChannelFactoryInitialize(int(sys.argv[4]), "lo")
pub = ChannelPublisher("rt/aprebot/test/close", String_)
pub.Init()
running = True

def write():
    while running:
        pub.Write(String_("x" * 64))
        time.sleep(0.0005)

threading.Thread(target=write, daemon=True).start()
received = [0]

def on_message(msg):
    received[0] += 1
    time.sleep(0.0005)  # a callback that takes a while widens the window

rng = random.Random(0)
for _ in range(n):
    sub = ChannelSubscriber("rt/aprebot/test/close", String_)
    sub.Init(on_message, 0)
    time.sleep(rng.uniform(0.005, 0.02))
    if mode == "plain":
        sub.Close()
    else:
        close_channel(sub)
        close_channel(sub)  # twice: nothing
running = False
time.sleep(0.01)
close_channel(pub)
close_channel(None)
print("closed", n, "received", received[0], flush=True)
"""

DOMAIN = 200 + os.getpid() % 30  # not tests/test_go2_bridge.py's (100..199)


def stress(mode: str, n: int, hang_s: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", STRESS, mode, str(n), str(hang_s), str(DOMAIN)],
                          capture_output=True, text=True, timeout=hang_s + 30)


@pytest.mark.integration
def test_closing_a_subscriber_while_messages_arrive_never_hangs():
    done = stress("guarded", 150, hang_s=40.0)
    assert done.returncode == 0 and "closed 150" in done.stdout, done.stdout[-2000:] + done.stderr[-4000:]
    assert int(done.stdout.split("received")[1]) > 150  # messages did arrive while it opened and closed
    assert "dds_close" not in done.stderr  # no warning: the layout is the SDK's known one


@pytest.mark.slow
def test_the_sdk_close_alone_hangs_under_the_same_stress():
    """The hazard close_channel guards against (a reference, not a requirement: it may pass by
    luck on a machine where the window is narrow)."""
    done = stress("plain", 400, hang_s=20.0)
    assert done.returncode != 0 and "Timeout" in done.stderr, done.stdout
