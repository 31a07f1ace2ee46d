"""Every shipped tree (trees/*.yaml): valid with the default config, builds, ticks, and shows readably."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import py_trees
import pytest
import yaml

from aprebot.cli.main import main
from aprebot.decision.controller import Controller
from aprebot.core.messages import BEHAVIOURS, Decision, Perception, RobotState, TrackSet
from aprebot.decision.tree.loader import check_tree

REPO = Path(__file__).resolve().parents[1]
TREES = sorted((REPO / "trees").glob("*.yaml"))
UUID_LIKE = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}")
TRACK_ID = 5




def test_the_shipped_trees_are_found():
    names = {p.name for p in TREES}
    assert {"aprebot.yaml", "ablation_no_reorient.yaml", "ablation_no_threat.yaml"} <= names


def _robot() -> RobotState:
    return RobotState(np.array([0.0, 0.0, 0.3]), np.zeros(3), 0.0)


def _approaching() -> TrackSet:
    """One track 2.5 m ahead and slightly left, walking at 1 m/s straight at the robot."""
    p = np.array([2.5, 0.4, 0.9])
    v = -np.array([p[0], p[1], 0.0]) / math.hypot(p[0], p[1])
    return TrackSet.from_arrays([TRACK_ID], [p], [v], [0.3], ["human"])


FRAMES = {
    "empty": lambda: Perception(0.0, _robot()),
    "approaching": lambda: Perception(0.0, _robot(), _approaching()),
    "approaching_in_camera": lambda: Perception(0.0, _robot(), _approaching(), _approaching()),
}


def _names_in(node) -> list[str]:
    """Every node's ``name`` in a tree file's parsed YAML (root and subtrees)."""
    out = []
    if isinstance(node, dict):
        if isinstance(node.get("name"), str) and "type" in node:
            out.append(node["name"])
        for v in node.values():
            out += _names_in(v)
    elif isinstance(node, list):
        for v in node:
            out += _names_in(v)
    return out


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_check_tree_finds_no_problem(tree, cfg):
    assert check_tree(tree, cfg) == []


@pytest.mark.parametrize("frame", sorted(FRAMES))
@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_tree_builds_and_ticks(tree, frame, cfg):
    ctrl = Controller(tree, cfg)
    d = ctrl.step(FRAMES[frame]())
    assert isinstance(d, Decision)
    assert d.behaviour in BEHAVIOURS
    assert d.behaviour in {"scan", "reorient", "track", "retreat", "reflex"}
    assert math.isfinite(d.yaw_rate)
    v = np.asarray(d.v_cmd, dtype=float)
    assert v.shape == (2,) and np.all(np.isfinite(v))
    assert 0.0 <= d.beta <= 1.0
    if frame == "empty":
        # nothing to react to: hold heading and stand still
        assert d.behaviour == "scan"
        assert d.target_id is None
        assert d.yaw_rate == 0.0 and np.all(v == 0.0)
        assert d.threat_lidar == 0.0
    else:
        # a person 2.5 m away closing at 1 m/s is engaged by every tree
        assert d.target_id == TRACK_ID
        assert d.threat_lidar > 0.0
        assert d.behaviour != "scan"


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_tree_keeps_ticking_over_changing_frames(tree, cfg):
    """One controller over empty -> approaching -> in camera -> empty: no state leaks into 'empty'."""
    ctrl = Controller(tree, cfg)
    seq = ["empty", "approaching", "approaching_in_camera", "empty"]
    decisions = [ctrl.step(_at(FRAMES[k](), 0.02 * i)) for i, k in enumerate(seq)]
    assert [d.t for d in decisions] == pytest.approx([0.0, 0.02, 0.04, 0.06])
    assert decisions[1].target_id == TRACK_ID and decisions[2].target_id == TRACK_ID
    last = decisions[-1]
    assert last.behaviour == "scan" and last.target_id is None
    assert last.yaw_rate == 0.0 and np.all(np.asarray(last.v_cmd) == 0.0)


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_with_nothing_around_the_root_succeeds(tree, cfg):
    """Idle is normal, not a failure: on an empty scene every tree's root returns SUCCESS (the
    evade leaves fail without a target, and the blend above them reports idle as success)."""
    ctrl = Controller(tree, cfg)
    for k in range(3):
        ctrl.step(_at(FRAMES["empty"](), 0.02 * k))
        assert ctrl.root.status == py_trees.common.Status.SUCCESS, k
    ctrl.step(_at(FRAMES["approaching"](), 0.06))  # engaged: turning (RUNNING) or evading, not failing
    assert ctrl.root.status in (py_trees.common.Status.RUNNING, py_trees.common.Status.SUCCESS)
    ctrl.step(_at(FRAMES["empty"](), 0.08))
    assert ctrl.root.status == py_trees.common.Status.SUCCESS
    bad = Perception(0.1, RobotState(np.array([np.nan, 0.0, 0.3]), np.zeros(3), 0.0))
    ctrl.step(bad)  # a real failure still fails (and the controller holds still)
    assert ctrl.root.status == py_trees.common.Status.FAILURE


def _at(frame: Perception, t: float) -> Perception:
    return Perception(t, frame.robot, frame.lidar, frame.camera)


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_tree_show_names_every_node_and_no_ids(tree, capsys):
    rc = main(["tree", "show", str(tree)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    data = yaml.safe_load(tree.read_text(encoding="utf-8"))
    names = _names_in(data)
    assert len(names) >= (1 if "extends" in data else 5)
    for name in names:
        assert re.search(rf"(^|[ ─])({re.escape(name)}) \[\w+\]$", out, re.M), f"node {name!r} not shown"
    assert not UUID_LIKE.search(out), "tree show leaks py_trees node ids"
    assert "Traceback" not in err


def test_node_parameter_orderings_are_refused_at_load_time(tmp_path, cfg):
    """Orderings between a node's own parameters (literal values bypass the config's rules)."""
    from aprebot.decision.tree.loader import check_tree

    f = tmp_path / "t.yaml"
    f.write_text(
        "root:\n"
        "  type: Sequence\n"
        "  children:\n"
        "    - type: BetaSchedule\n"
        "      threat_low: 0.9\n"
        "      threat_high: 0.6\n"
        "    - type: Scan\n"
        "    - type: NavigateRetreat\n"
        "      mode: ttc\n"
        "      retreat_ttc_s: 5.0\n"
        "      retreat_off_ttc_s: 4.0\n"
    )
    messages = check_tree(f, cfg)
    assert any(m.startswith(f"{f}:6:20:") and "threat_high (0.6) must exceed threat_low (0.9)" in m
               for m in messages), messages
    assert any(m.startswith(f"{f}:10:22:") and "retreat_ttc_s (5.0) must not exceed retreat_off_ttc_s (4.0)" in m
               for m in messages), messages


def _incoming(ttc_s: float, in_camera: bool) -> Perception:
    """A ball 3 m away, 60° left of the heading, flying straight at the robot with TTC ``ttc_s``."""
    bearing = math.radians(60.0)
    p = np.array([3.0 * math.cos(bearing), 3.0 * math.sin(bearing), 0.3])
    v = -(p - _robot().p) / 3.0 * (3.0 / ttc_s)
    v[2] = 0.0
    tracks = TrackSet.from_arrays([TRACK_ID], [p], [v], [0.1], ["ball"])
    return Perception(0.0, _robot(), tracks, tracks if in_camera else TrackSet.empty())


@pytest.mark.parametrize("in_camera", [False, True], ids=["reorient", "track"])
@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_turning_yields_to_the_reflex_in_a_fast_engagement(tree, in_camera, cfg):
    """docs/design.md §7: at TTC 0.5 s (< reflex.horizon_s) the tree does not turn; at 3 s it does
    (toward the target, left), unless the tree never turns toward a target (w/o reorientation:
    heading held, seen by the camera or not)."""
    assert cfg.reflex.horizon_s == 0.8
    slow = Controller(tree, cfg).step(_incoming(3.0, in_camera))
    fast = Controller(tree, cfg).step(_incoming(0.5, in_camera))
    assert slow.target_id == fast.target_id == TRACK_ID
    assert fast.yaw_rate == 0.0 and fast.behaviour not in ("reorient", "track")
    if tree.name == "ablation_no_reorient.yaml":
        assert slow.yaw_rate == 0.0  # heading held: it never turns toward a target
    else:
        assert slow.yaw_rate > 0.5
