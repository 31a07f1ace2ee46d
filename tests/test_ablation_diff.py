"""Each ablation of Table II differs from the full system in exactly one mechanism (issue 27).

Every row is built as ``aprebot paper`` builds it (:data:`aprebot.eval.paper.tables.ROWS`: the
row's config with its overlays, its tree file loaded and built by the
:class:`~aprebot.decision.controller.Controller` the campaign runs), and then diffed against the
full system: the config key by key, and the built py_trees tree node by node (type, name,
position among its siblings, resolved parameters). The differences found must be exactly those
of the row's allow-list below, values included; any other is named in the failure message, and
so is an allowed one that has gone. The trees' content is never written down here: only what
each mechanism changes.

- w/o Prediction: the states as tracked, not predicted forward (``prediction.enabled`` false).
- w/o Reorient.: the heading held: the heading subtree keeps only Scan (no Reorient, no Track).
- w/o Threat: the fixed TTC rule in place of Eq. 1's threat wherever the full system reads it:
  the target by shortest TTC, β by a TTC switch, the retreat on a TTC rule at a fixed speed, the
  turn at a constant gain instead of one scaled by the threat gap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from difflib import SequenceMatcher
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from aprebot.config import load_config
from aprebot.core.messages import Perception, RobotState, TrackSet
from aprebot.decision.controller import Controller
from aprebot.decision.tree.loader import SUBTREE, LoadedTree, TreeNodeInfo
from aprebot.decision.tree.registry import REGISTRY
from aprebot.eval.paper.tables import ROW, TABLE2, PaperOptions, _row_setup

REPO = Path(__file__).resolve().parents[1]
FULL = "full"
ABLATIONS = ("no_prediction", "no_reorient", "no_threat")
_MISSING = "<missing>"


# ---------------------------------------------------------------- building a row as `aprebot paper` does


@dataclass
class Node:
    """One node of a built tree: its registered type, name, resolved parameters, where each
    parameter's value comes from (:func:`read_from`) and its children."""

    type: str
    name: str
    params: dict[str, Any]
    sources: dict[str, str] = field(default_factory=dict)
    children: list[Node] = field(default_factory=list)


@dataclass
class System:
    """What a row runs: method and perception, the effective config, the built tree."""

    method: str
    perception: str | None
    config: Any
    tree: Node


def built_tree(loaded: LoadedTree) -> Node:
    """The built py_trees tree of ``loaded``, node for node, with each node's type and parameters
    (a node's own ``params`` where it keeps them, else what the loader built it with)."""
    return _walk(loaded.root, loaded.info)


def _walk(node, info: TreeNodeInfo) -> Node:
    while info.type_name == SUBTREE:  # a reference builds no node of its own: its subtree's root
        (info,) = info.children
    spec = REGISTRY[info.type_name]
    assert type(node) is spec.cls, f"{node.name}: built {type(node).__name__}, declared {info.type_name}"
    declared = {k: v for k, (v, _) in info.params.items()}
    params = dict(getattr(node, "params", declared))
    assert params.keys() == declared.keys(), f"{node.name}: built with {sorted(params)}, declared {sorted(declared)}"
    kids = list(node.children)
    assert len(kids) == len(info.children), f"{node.name}: {len(kids)} children built, {len(info.children)} declared"
    sources = {k: read_from(src) for k, (_, src) in info.params.items()}
    return Node(info.type_name, node.name, params, sources, [_walk(k, i) for k, i in zip(kids, info.children)])


def read_from(source: str) -> str:
    """``config KEY`` for a value read from a config key (so ``--config``/``--set`` reach it),
    ``fixed`` for a literal or a declared default (the loader's source texts)."""
    if source.startswith("config "):
        return "config " + source[len("config "):].split(",", 1)[0].lstrip("$")
    return "fixed"


def build(tree: str | Path, config, method: str = "aprebot", perception: str | None = "lidar+camera") -> System:
    return System(method, perception, config, built_tree(Controller(tree, config).tree))


def build_row(name: str) -> System:
    """Row ``name`` of ``aprebot paper`` with no user overlays: its config and its built tree."""
    row = ROW[name]
    config, _, tree = _row_setup(row, PaperOptions())
    return build(tree, config, row.method, row.perception)


@pytest.fixture(scope="module")
def rows() -> dict[str, System]:
    return {name: build_row(name) for name in (FULL, "aprebot", *ABLATIONS)}


# ---------------------------------------------------------------- the diff


def node_text(type_name: str, params: dict[str, Any]) -> str:
    """``Type(key=value, ...)``: how an added node is shown (its parameters sorted)."""
    return f"{type_name}(" + ", ".join(f"{k}={params[k]!r}" for k in sorted(params)) + ")"


def system_diff(a: System, b: System) -> dict[str, tuple[Any, Any]]:
    """Every difference from ``a`` to ``b`` as ``what -> (a's, b's)``: ``row method`` and ``row
    perception``; ``config KEY``; for a node both have (PATH: the node names from the root, as in
    ``a``), ``tree PATH: name | position | param KEY``, and ``tree PATH: param KEY read from`` where
    the value is the same but not read from the same config key (an overlay or ``--set`` given to
    ``aprebot paper`` would reach one row and not the other); ``tree PATH: node`` for a node only
    one has (its type in ``a``; its type and parameters in ``b``). Siblings are matched in order
    by type."""
    out: dict[str, tuple[Any, Any]] = {}
    if a.method != b.method:
        out["row method"] = (a.method, b.method)
    if a.perception != b.perception:
        out["row perception"] = (a.perception, b.perception)
    for key in list(dict.fromkeys([*a.config.keys(), *b.config.keys()])):
        va = a.config.get(key) if a.config.has(key) else _MISSING
        vb = b.config.get(key) if b.config.has(key) else _MISSING
        if va != vb:
            out[f"config {key}"] = (va, vb)
    if a.tree.name != b.tree.name:
        out["tree root: name"] = (a.tree.name, b.tree.name)
    _node_diff(a.tree, b.tree, "root", out)
    return out


def _node_diff(a: Node, b: Node, path: str, out: dict) -> None:
    for key in sorted(a.params.keys() | b.params.keys()):
        va, vb = a.params.get(key, _MISSING), b.params.get(key, _MISSING)
        if va != vb:
            out[f"tree {path}: param {key}"] = (va, vb)
        elif a.sources.get(key) != b.sources.get(key):  # equal now, but one would not follow a --set
            out[f"tree {path}: param {key} read from"] = (a.sources.get(key), b.sources.get(key))
    match = SequenceMatcher(a=[c.type for c in a.children], b=[c.type for c in b.children], autojunk=False)
    for tag, i1, i2, j1, j2 in match.get_opcodes():
        if tag == "equal":
            for i, j in zip(range(i1, i2), range(j1, j2)):
                ca, cb = a.children[i], b.children[j]
                here = f"{path} / {ca.name}"
                if ca.name != cb.name:
                    out[f"tree {here}: name"] = (ca.name, cb.name)
                if i != j:
                    out[f"tree {here}: position"] = (i, j)
                _node_diff(ca, cb, here, out)
            continue
        for c in a.children[i1:i2]:
            _only(c, f"{path} / {c.name}", out, removed=True)
        for c in b.children[j1:j2]:
            _only(c, f"{path} / {c.name}", out, removed=False)


def _only(n: Node, path: str, out: dict, removed: bool) -> None:
    out[f"tree {path}: node"] = (n.type, None) if removed else (None, node_text(n.type, n.params))
    for c in n.children:
        _only(c, f"{path} / {c.name}", out, removed)


def unexplained(diff: dict, allowed: dict) -> list[str]:
    """One line per difference the allow-list does not explain, per allowed difference with other
    values, and per allowed difference that is not there."""
    lines = []
    for what, (a, b) in diff.items():
        if what not in allowed:
            lines.append(f"{what}: {a!r} -> {b!r} (not part of the mechanism)")
        elif allowed[what] != (a, b):
            lines.append(f"{what}: {a!r} -> {b!r}, the mechanism's is {allowed[what][0]!r} -> {allowed[what][1]!r}")
    lines += [f"{what}: should be {a!r} -> {b!r}, does not differ" for what, (a, b) in allowed.items()
              if what not in diff]
    return lines


# ---------------------------------------------------------------- the allow-lists: one mechanism each

TARGET = "root / Perceive / Target switching"
HEADING = "root / Act / Yaw limit / Yield to reflex / Heading"
EVADE = "root / Act / Beta blend / Evade"
RETREAT = f"{EVADE} / Retreat and reflex / Retreat"


def allowed(name: str, c) -> dict[str, tuple[Any, Any]]:
    """What ablation ``name`` changes against the full system, ``what -> (full's, ablation's)``
    (config values from ``c``, the default config)."""
    return {
        # the tracked states, not predicted forward: the perception source is not wrapped
        "no_prediction": {
            "config prediction.enabled": (True, False),
        },
        # heading held: no turn toward the target, seen by the camera (Track) or not (Reorient)
        "no_reorient": {
            "tree root: name": ("APREBot", "APREBot w/o reorientation"),
            f"tree {HEADING} / Track: node": ("Track", None),
            f"tree {HEADING} / Reorient: node": ("Reorient", None),
            f"tree {HEADING} / Scan: position": (2, 0),
        },
        # the fixed TTC rule wherever the full system reads Eq. 1's threat
        "no_threat": {
            "tree root: name": ("APREBot", "APREBot w/o threat"),
            # the target: the shortest TTC (under ttc_rule.engage_ttc_s), switched on 1/TTC
            f"tree {TARGET}: param rank_by": ("threat", "ttc"),
            f"tree {TARGET} / Most threatening: name": ("Most threatening", "Shortest TTC"),
            f"tree {TARGET} / Most threatening: param rank_by": ("threat", "ttc"),
            # the turn: a constant gain, not k_psi times the threat gap [T^L_max - T^C]+
            f"tree {HEADING} / Track: param use_threat_gap": (True, False),
            f"tree {HEADING} / Reorient: param use_threat_gap": (True, False),
            # beta: 1 under ttc_rule.reflex_ttc_s, else 0, in place of g(T)
            f"tree {EVADE} / Beta: node": ("BetaSchedule", None),
            f"tree {EVADE} / TTC switch: node": (None, node_text("TTCSchedule",
                                                                 {"reflex_ttc_s": c.ttc_rule.reflex_ttc_s})),
            # the retreat: on under ttc_rule.retreat_ttc_s, at ttc_rule.retreat_speed_m_s
            f"tree {RETREAT}: param mode": ("threat", "ttc"),
        },
    }[name]


# ---------------------------------------------------------------- the tests


def test_the_ablations_are_table_ii_s_rows_beside_the_full_system():
    assert set(TABLE2) == {FULL, *ABLATIONS}
    assert ROW[FULL].campaign == ROW["aprebot"].campaign  # Table II's full row IS Table I's campaign


def test_the_full_row_is_the_table_i_system(rows):
    assert system_diff(rows["aprebot"], rows[FULL]) == {}


@pytest.mark.parametrize("name", ABLATIONS)
def test_each_ablation_differs_from_the_full_system_in_its_mechanism_only(name, rows, cfg):
    full, ablation = rows[FULL], rows[name]
    assert len(list(_nodes(full.tree))) >= 20 and len(full.config.keys()) > 100  # the diff sees everything
    problems = unexplained(system_diff(full, ablation), allowed(name, cfg))
    assert not problems, f"{name} (row of aprebot paper) against the full system:\n" + "\n".join(problems)


def _nodes(n: Node):
    yield n
    for c in n.children:
        yield from _nodes(c)


# ---------------------------------------------------------------- the diff names a second change


def _copy_trees(tmp_path: Path, ablation: str, edit) -> Path:
    """trees/aprebot.yaml and trees/``ablation`` copied into ``tmp_path``, the copy's YAML passed
    through ``edit(data)`` (which changes it in place); the copy's path."""
    (tmp_path / "aprebot.yaml").write_text((REPO / "trees" / "aprebot.yaml").read_text())
    data = yaml.safe_load((REPO / "trees" / ablation).read_text())
    edit(data)
    out = tmp_path / ablation
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def test_a_second_change_in_an_ablation_tree_is_named(tmp_path, rows, cfg):
    """no_reorient that also retreats on the TTC rule: the retreat's mode is named, and nothing
    else is reported."""
    def also_ttc_retreat(data):
        data["subtrees"]["retreat"] = {"type": "NavigateRetreat", "name": "Retreat", "mode": "ttc"}

    edited = build(_copy_trees(tmp_path, "ablation_no_reorient.yaml", also_ttc_retreat), cfg)
    problems = unexplained(system_diff(rows[FULL], edited), allowed("no_reorient", cfg))
    assert problems == [f"tree {RETREAT}: param mode: 'threat' -> 'ttc' (not part of the mechanism)"]


def test_a_changed_node_of_the_mechanism_is_named(tmp_path, rows, cfg):
    """no_threat whose TTC switch reads a literal threshold: the added node's parameters are part
    of the comparison."""
    def literal_threshold(data):
        data["subtrees"]["beta"]["reflex_ttc_s"] = 0.5

    edited = build(_copy_trees(tmp_path, "ablation_no_threat.yaml", literal_threshold), cfg)
    problems = unexplained(system_diff(rows[FULL], edited), allowed("no_threat", cfg))
    assert problems == [f"tree {EVADE} / TTC switch: node: None -> 'TTCSchedule(reflex_ttc_s=0.5)', the "
                        f"mechanism's is None -> 'TTCSchedule(reflex_ttc_s={cfg.ttc_rule.reflex_ttc_s!r})'"]


def test_an_ablation_that_no_longer_ablates_is_named(tmp_path, rows, cfg):
    """no_reorient whose heading subtree is the full system's again: each missing difference is named."""
    full_heading = yaml.safe_load((REPO / "trees" / "aprebot.yaml").read_text())["subtrees"]["heading"]

    def restore(data):
        data["subtrees"]["heading"] = full_heading

    edited = build(_copy_trees(tmp_path, "ablation_no_reorient.yaml", restore), cfg)
    problems = unexplained(system_diff(rows[FULL], edited), allowed("no_reorient", cfg))
    assert sorted(problems) == sorted([
        f"tree {HEADING} / Track: node: should be 'Track' -> None, does not differ",
        f"tree {HEADING} / Reorient: node: should be 'Reorient' -> None, does not differ",
        f"tree {HEADING} / Scan: position: should be 2 -> 0, does not differ",
    ])


def test_a_second_key_in_the_prediction_overlay_is_named(tmp_path, rows):
    """config/ablations/no_prediction.yaml with one more key: that key is named."""
    overlay = yaml.safe_load((REPO / "config" / "ablations" / "no_prediction.yaml").read_text())
    overlay["reflex"] = {"horizon_s": 0.5}
    f = tmp_path / "no_prediction.yaml"
    f.write_text(yaml.safe_dump(overlay))
    config = load_config([f])
    edited = build(REPO / "trees" / "aprebot.yaml", config)
    problems = unexplained(system_diff(rows[FULL], edited), allowed("no_prediction", config))
    was = rows[FULL].config.reflex.horizon_s
    assert problems == [  # the key, and the tree's node that reads it
        f"config reflex.horizon_s: {was!r} -> 0.5 (not part of the mechanism)",
        f"tree root / Act / Yaw limit / Yield to reflex: param horizon_s: {was!r} -> 0.5 (not part of the mechanism)",
    ]


def test_a_parameter_that_would_not_follow_a_set_is_named(tmp_path, rows, cfg):
    """no_threat whose target switching holds switch_ticks as a literal of today's value: equal
    under the defaults, but ``aprebot paper --set target.switch_ticks=...`` would reach only the
    full system, so it is named."""
    def literal_ticks(data):
        data["subtrees"]["target"]["switch_ticks"] = cfg.target.switch_ticks

    edited = build(_copy_trees(tmp_path, "ablation_no_threat.yaml", literal_ticks), cfg)
    problems = unexplained(system_diff(rows[FULL], edited), allowed("no_threat", cfg))
    assert problems == [f"tree {TARGET}: param switch_ticks read from: 'config target.switch_ticks' -> 'fixed' "
                        "(not part of the mechanism)"]


# ---------------------------------------------------------------- what the mechanisms do


def _ball_at_60_deg_left(in_camera: bool):
    """A ball 3 m away, 60° left of the heading, flying at the robot with TTC 3 s (> reflex.horizon_s)."""
    robot = RobotState(np.array([0.0, 0.0, 0.3]), np.zeros(3), 0.0)
    bearing = math.radians(60.0)
    p = np.array([3.0 * math.cos(bearing), 3.0 * math.sin(bearing), 0.3])
    v = -(p - robot.p) / 3.0
    v[2] = 0.0
    tracks = TrackSet.from_arrays([5], [p], [v], [0.1], ["ball"])
    return Perception(0.0, robot, tracks, tracks if in_camera else TrackSet.empty())


@pytest.mark.parametrize("in_camera", [False, True], ids=["unseen", "in_camera"])
def test_without_reorientation_the_heading_is_held(in_camera):
    """The full system turns toward the ball (left) whether the camera has it or not; w/o
    Reorient. holds the heading in both cases, with the same target."""
    decisions = {}
    for name in (FULL, "no_reorient"):
        row = ROW[name]
        config, _, tree = _row_setup(row, PaperOptions())
        decisions[name] = Controller(tree, config).step(_ball_at_60_deg_left(in_camera))
    assert decisions[FULL].yaw_rate > 0.5
    assert decisions["no_reorient"].yaw_rate == 0.0 and decisions["no_reorient"].behaviour not in ("reorient", "track")
    assert decisions["no_reorient"].target_id == decisions[FULL].target_id == 5
