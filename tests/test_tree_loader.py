"""Tree loader: every class of problem is refused with FILE:LINE:COL, valid trees build and tick."""

from __future__ import annotations

import os
import re
import textwrap
from pathlib import Path

import py_trees
import pytest

from aprebot.config.params import Param
from aprebot.decision.tree.display import render_tree, render_types
from aprebot.decision.tree.loader import NodeParamError, TreeError, check_tree, load_tree
from aprebot.decision.tree.registry import BuildContext, register

DATA = Path(__file__).parent / "data" / "trees"
Status = py_trees.common.Status


# ----------------------------------------------------------------------------- test node types


class _Leaf(py_trees.behaviour.Behaviour):
    """Counts its ticks and succeeds."""

    KIND = "leaf"
    PARAMS = (Param("gain", float, 1.0, unit="m", description="a gain", lo=0.0),)

    def __init__(self, name, params, ctx, children):
        super().__init__(name=name)
        self.params = params
        self.ticks = 0

    def update(self):
        self.ticks += 1
        return Status.SUCCESS


class _YawLimit(py_trees.decorators.Decorator):
    """Passes its child's status through."""

    KIND = "decorator"
    PARAMS = (
        Param("max_rate_rad_s", float, unit="rad/s", description="yaw-rate limit", lo=0.0, lo_open=True),
    )

    def __init__(self, name, params, ctx, children):
        super().__init__(name=name, child=children[0])
        self.params = params

    def update(self):
        return self.decorated.status


class _Writer(_Leaf):
    """Writes test/target."""

    PARAMS = ()
    WRITES = ("test/target",)


class _Reader(_Leaf):
    """Reads test/target; its threshold defaults to a config key."""

    PARAMS = (Param("threshold", float, unit="-", description="a threshold", config="beta.threshold"),)
    READS = ("test/target",)


class _Fussy(_Leaf):
    """Refuses a limit of 10 or more in its constructor."""

    PARAMS = (Param("limit", float, 1.0, description="a limit"),)

    def __init__(self, name, params, ctx, children):
        if params["limit"] >= 10:
            raise NodeParamError("limit", "must be below 10 for this test node")
        super().__init__(name, params, ctx, children)


register(_Leaf, type_name="TestLeaf")
register(_YawLimit, type_name="TestYawRateSaturation")
register(_Writer, type_name="TestWriter")
register(_Reader, type_name="TestReader")
register(_Fussy, type_name="TestFussy")


class FakeConfig:
    """The few Config methods the loader uses."""

    def __init__(self, values):
        self.values = dict(values)

    def get(self, key):
        return self.values[key]

    def has(self, key):
        return key in self.values

    def source(self, key):
        return "config/test.yaml:3:5"

    def keys(self):
        return list(self.values)


CONFIG = FakeConfig({"beta.threshold": 0.3, "beta.threat_high": 0.8, "limits.yaw_rate": 1.5, "limits.bad": -2.0})


def ctx(config=CONFIG):
    return BuildContext(config=config)


def write(tmp_path, text, name="x.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text).lstrip("\n"))
    return str(path)


def problems(path, config=CONFIG):
    with pytest.raises(TreeError) as info:
        load_tree(path, ctx(config), outputs=())
    assert str(info.value) == "\n".join(info.value.messages)
    return info.value.messages


# ----------------------------------------------------------------------------- node errors


def test_unknown_node_type(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - type: TestLeaf
            - name: Yaw limit
              type: TestYawRateSaturaton
              max_rate_rad_s: 1.0
              child: {type: TestLeaf}
        """)
    assert problems(p) == [
        f"{p}:6:13: unknown node type 'TestYawRateSaturaton' (did you mean 'TestYawRateSaturation'?)"
    ]


def test_unknown_parameter(tmp_path):
    p = write(tmp_path, """
        root:
          name: Yaw limit
          type: TestYawRateSaturation
          max_rate: 1.0
          child: {type: TestLeaf}
        """)
    assert problems(p) == [
        f"{p}:4:3: node 'Yaw limit' (TestYawRateSaturation): unknown parameter 'max_rate'"
        " (did you mean 'max_rate_rad_s'?)",
        f"{p}:2:3: node 'Yaw limit' (TestYawRateSaturation): missing parameter 'max_rate_rad_s'"
        " ([rad/s] yaw-rate limit)",
    ]


def test_a_replaced_node_type_and_a_moved_parameter_say_what_to_write_instead(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - type: TTCBlend
              child: {type: TestLeaf}
            - type: BetaBlend
              threat_low: 0.2
              child: {type: TestLeaf}
        """)
    found = problems(p)
    assert f"{p}:4:13: unknown node type 'TTCBlend': it is now a BetaBlend whose child starts with a " \
           "TTCSchedule leaf (reflex_ttc_s), as trees/ablation_no_threat.yaml does" in found
    assert any(m.startswith(f"{p}:7:7: ") and "'threat_low' moved to the BetaSchedule leaf" in m for m in found)


def test_missing_parameter(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - name: Yaw limit
              type: TestYawRateSaturation
              child: {type: TestLeaf}
        """)
    assert problems(p) == [
        f"{p}:4:7: node 'Yaw limit' (TestYawRateSaturation): missing parameter 'max_rate_rad_s'"
        " ([rad/s] yaw-rate limit)"
    ]


def test_bad_parameter_value(tmp_path):
    p = write(tmp_path, """
        root:
          name: Yaw limit
          type: TestYawRateSaturation
          max_rate_rad_s: -1
          child: {type: TestLeaf, gain: fast}
        """)
    assert problems(p) == [
        f"{p}:4:19: node 'Yaw limit' (TestYawRateSaturation): parameter 'max_rate_rad_s':"
        " expected a number > 0, found -1",
        f"{p}:5:33: node 'TestLeaf' (TestLeaf): parameter 'gain': expected a number >= 0, found 'fast'",
    ]


def test_child_counts(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - name: Yaw limit
              type: TestYawRateSaturation
              max_rate_rad_s: 1
              children: [{type: TestLeaf}, {type: TestLeaf}]
            - type: TestLeaf
              child: {type: TestLeaf}
            - type: Selector
              children: []
        """)
    assert problems(p) == [
        f"{p}:4:7: node 'Yaw limit' (TestYawRateSaturation) takes exactly one child, found 2",
        f"{p}:8:7: node 'TestLeaf' (TestLeaf) takes no children, found 1",
        f"{p}:10:7: node 'Selector' (Selector) takes one or more children, found 0",
    ]


def test_decorator_accepts_one_element_children_list(tmp_path):
    p = write(tmp_path, """
        root:
          type: TestYawRateSaturation
          max_rate_rad_s: 1
          children: [{type: TestLeaf}]
        """)
    tree = load_tree(p, ctx(), outputs=())
    assert [c.name for c in tree.root.children] == ["TestLeaf"]


def test_node_constructor_param_error(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - {type: TestFussy, name: Picky, limit: 12}
            - {type: TestFussy}
        """)
    assert problems(p) == [
        f"{p}:4:45: node 'Picky' (TestFussy): parameter 'limit': must be below 10 for this test node"
    ]
    assert check_tree(p, CONFIG, outputs=()) == problems(p)


# ----------------------------------------------------------------------------- subtrees


def test_unknown_subtree(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - type: Subtree
              tree: evdae
        subtrees:
          evade: {type: TestLeaf}
        """)
    assert problems(p) == [f"{p}:5:13: unknown subtree 'evdae' (did you mean 'evade'?)"]


def test_subtree_cycle(tmp_path):
    p = write(tmp_path, """
        root: {type: Subtree, tree: a}
        subtrees:
          a:
            type: Sequence
            children:
              - {type: Subtree, tree: b}
          b:
            type: Inverter
            child: {type: Subtree, tree: a}
          self_loop:
            type: Inverter
            child: {type: Subtree, tree: self_loop}
        """)
    assert problems(p) == [
        f"{p}:9:34: subtree 'a' includes itself: a -> b -> a",
        f"{p}:12:34: subtree 'self_loop' includes itself: self_loop -> self_loop",
    ]


def test_subtree_used_twice_builds_and_ticks():
    path = str(DATA / "subtree_twice.yaml")
    tree = load_tree(path, ctx(), outputs=())
    assert tree.description == "Two guarded copies of one subtree"
    root = tree.root
    assert root.name == "Main"
    first, second = root.children[1], root.children[2]
    assert (first.name, second.name) == ("First copy", "Yaw limit")
    assert first is not second and first.decorated is not second.decorated
    counts = [n for n in root.iterate() if isinstance(n, _Leaf) and n.name == "Count"]
    assert len(counts) == 2 and counts[0] is not counts[1]
    for _ in range(3):
        root.tick_once()
    assert root.status == Status.SUCCESS
    assert [c.ticks for c in counts] == [3, 3]
    assert counts[0].params["gain"] == 2.0 and isinstance(counts[0].params["gain"], float)
    assert first.params["max_rate_rad_s"] == 1.5
    assert check_tree(path, CONFIG, outputs=()) == []


# ----------------------------------------------------------------------------- extends: one tree file on another

BASE = """
    root:
      type: Sequence
      name: Base
      children:
        - {type: Subtree, tree: first}
        - {type: Subtree, tree: second}
    subtrees:
      first: {type: TestLeaf, name: One, gain: 1.0}
      second:
        type: TestYawRateSaturation
        name: Limit
        max_rate_rad_s: $limits.yaw_rate
        child: {type: Subtree, tree: first}
    """


def test_extends_replaces_the_named_subtrees_everywhere_the_base_uses_them(tmp_path):
    write(tmp_path, BASE, "base.yaml")
    (tmp_path / "variants").mkdir()
    p = write(tmp_path, """
        # a variant of base.yaml
        extends: ../base.yaml
        name: Variant
        subtrees:
          first: {type: TestLeaf, name: Two, gain: 2.0}
        """, "variants/v.yaml")
    tree = load_tree(p, ctx(), outputs=())
    assert tree.path == p and tree.description == "a variant of base.yaml"
    assert tree.files == (p, str(tmp_path / "variants" / "../base.yaml"))
    root = tree.root
    assert root.name == "Variant" and tree.info.name == "Variant"
    leaves = [n for n in root.iterate() if isinstance(n, _Leaf)]
    assert [(n.name, n.params["gain"]) for n in leaves] == [("Two", 2.0), ("Two", 2.0)]
    limit = root.children[1]
    assert limit.name == "Limit" and limit.params["max_rate_rad_s"] == 1.5
    text = render_tree(tree)
    assert f"literal at {p}:5:" in text  # the replacement's value, in the file that gives it
    assert f"literal at {tmp_path / 'variants' / '../base.yaml'}:" in text  # the base's own, in the base
    root.tick_once()
    assert root.status == Status.SUCCESS


def test_extends_reports_each_problem_in_the_file_it_is_written_in(tmp_path):
    base = write(tmp_path, BASE.replace("max_rate_rad_s: $limits.yaw_rate", "max_rate_rad_s: $limits.bad"),
                 "base.yaml")
    p = write(tmp_path, """
        extends: base.yaml
        subtrees:
          first: {type: TestLeaf, gian: 2.0}
          frist: {type: TestLeaf}
        """)
    assert problems(p) == [
        f"{p}:3:27: node 'TestLeaf' (TestLeaf): unknown parameter 'gian' (did you mean 'gain'?)",
        f"{tmp_path / 'base.yaml'}:12:21: node 'Limit' (TestYawRateSaturation): parameter 'max_rate_rad_s':"
        " config key 'limits.bad': expected a number > 0, found -2.0",
        f"{p}:4:3: subtree 'frist' replaces none of {tmp_path / 'base.yaml'}'s subtrees and nothing uses it"
        " (did you mean 'first'?)",
    ]
    assert base


def test_extends_problems_name_the_extends_value(tmp_path):
    p = write(tmp_path, "extends: nowhere.yaml\n")
    (msg,) = problems(p)
    assert msg.startswith(f"{p}:1:10: extends 'nowhere.yaml': ") and "file not found" in msg
    p = write(tmp_path, "extends: [a.yaml]\n", "list.yaml")
    assert problems(p) == [f"{p}:1:10: 'extends' must be a non-empty string, found a list of 1",
                           f"{p}:1:1: missing 'root' (the tree's top node)"]
    write(tmp_path, "extends: b.yaml\nroot: {type: TestLeaf}\n", "a.yaml")
    write(tmp_path, "extends: a.yaml\n", "b.yaml")
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    assert problems(str(a)) == [f"{b}:1:10: 'extends' makes a cycle: {a} -> {b} -> {tmp_path / 'a.yaml'}"]


# ----------------------------------------------------------------------------- config references


def test_config_references_and_sources(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - {type: TestWriter}
            - {type: TestYawRateSaturation, name: Yaw, max_rate_rad_s: $limits.yaw_rate, child: {type: TestReader}}
            - {type: TestLeaf, gain: 0.5}
            - {type: TestLeaf, name: Plain}
        """)
    info = load_tree(p, ctx(), outputs=()).info
    yaw, leaf, plain = info.children[1], info.children[2], info.children[3]
    assert yaw.params["max_rate_rad_s"] == (1.5, "config $limits.yaw_rate, from config/test.yaml:3:5")
    assert yaw.children[0].params["threshold"] == (0.3, "config beta.threshold, from config/test.yaml:3:5")
    assert leaf.params["gain"] == (0.5, f"literal at {p}:6:30")
    assert plain.params["gain"] == (1.0, "default")


def test_config_reference_errors(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - {type: TestWriter}
            - {type: TestYawRateSaturation, max_rate_rad_s: $limits.yaw_rat, child: {type: TestLeaf}}
            - {type: TestYawRateSaturation, max_rate_rad_s: $limits.bad, child: {type: TestReader}}
        """)
    assert problems(p, FakeConfig({"limits.yaw_rate": 1.0, "limits.bad": -2.0})) == [
        f"{p}:5:53: node 'TestYawRateSaturation' (TestYawRateSaturation): parameter 'max_rate_rad_s':"
        " unknown config key 'limits.yaw_rat' (did you mean 'limits.yaw_rate'?)",
        f"{p}:6:53: node 'TestYawRateSaturation' (TestYawRateSaturation): parameter 'max_rate_rad_s':"
        " config key 'limits.bad': expected a number > 0, found -2.0",
        f"{p}:6:73: node 'TestReader' (TestReader): missing parameter 'threshold' (a threshold);"
        " config key 'beta.threshold' is not set",
    ]


# ----------------------------------------------------------------------------- structure


def test_top_level_problems(tmp_path):
    p = write(tmp_path, """
        # comment
        descripton: hi
        subtree: {}
        """)
    assert problems(p) == [
        f"{p}:2:1: unknown top-level key 'descripton' (did you mean 'description'?)"
        " (allowed: description, name, extends, root, subtrees)",
        f"{p}:3:1: unknown top-level key 'subtree' (did you mean 'subtrees'?)"
        " (allowed: description, name, extends, root, subtrees)",
        f"{p}:2:1: missing 'root' (the tree's top node)",
    ]
    q = write(tmp_path, "- a\n- b\n", "list.yaml")
    assert problems(q) == [f"{q}:1:1: a tree file must be a mapping with a 'root' node, found a list of 2"]
    e = write(tmp_path, "# nothing\n", "empty.yaml")
    assert problems(e) == [f"{e}:1:1: a tree file must be a mapping with a 'root' node, found an empty file"]


def test_node_shape_problems(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - TestLeaf
            - {name: Nameless}
            - {type: 3}
            - {type: TestLeaf, name: 7}
            - {type: Inverter, child: {type: TestLeaf}, children: [{type: TestLeaf}]}
            - {type: Selector, children: {type: TestLeaf}}
            - {type: Inverter, child: [{type: TestLeaf}]}
        """)
    assert problems(p) == [
        f"{p}:4:7: expected a node (a mapping with a 'type'), found 'TestLeaf'",
        f"{p}:5:7: node 'Nameless': missing 'type' (a registered node type or 'Subtree';"
        " see `aprebot tree types`)",
        f"{p}:6:14: node: 'type' must be a string, found 3",
        f"{p}:7:30: node (TestLeaf): 'name' must be a non-empty string, found 7",
        f"{p}:8:49: node 'Inverter' (Inverter): give 'child' (one node) or 'children' (a list), not both",
        f"{p}:8:7: node 'Inverter' (Inverter) takes exactly one child, found 2",
        f"{p}:9:34: node 'Selector' (Selector): 'children' must be a list of nodes, found a mapping",
        f"{p}:9:7: node 'Selector' (Selector) takes one or more children, found 0",
        f"{p}:10:31: node 'Inverter' (Inverter): 'child' must be one node (a mapping);"
        " use 'children' for a list",
        f"{p}:10:7: node 'Inverter' (Inverter) takes exactly one child, found 0",
    ]


def test_blackboard_wiring(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children:
            - type: TestReader
              name: Reorient
        """)
    assert problems(p) == [
        f"{p}:4:7: node 'Reorient' (TestReader) reads 'test/target' but no node in this tree writes it"
    ]
    ok = write(tmp_path, """
        root:
          type: Sequence
          children: [{type: TestReader}, {type: TestWriter}]
        """, "ok.yaml")
    assert check_tree(ok, CONFIG, outputs=()) == []


# ------------------------------------------------------------ writers that can run in one tick


class _Filter(py_trees.decorators.Decorator):
    """Rewrites test/target after its child wrote it (a filter, not a second writer)."""

    KIND = "decorator"
    PARAMS = ()
    READS = ("test/target",)
    WRITES = ("test/target",)

    def __init__(self, name, params, ctx, children):
        super().__init__(name=name, child=children[0])

    def update(self):
        return self.decorated.status


register(_Filter, type_name="TestFilter")


def _mark(path: Path, needle: str, nth: int = 0) -> str:
    """``FILE:LINE:COL`` of the ``nth`` node of type ``needle`` (block ``- type:`` or flow ``{type:``)."""
    hits = []
    for i, line in enumerate(path.read_text().splitlines(), 1):
        for m in re.finditer(rf"(?:- |\{{)type: {needle}\b", line):
            hits.append(f"{path}:{i}:{m.start() + (3 if m.group().startswith('- ') else 1)}")
    return hits[nth]


def test_heading_leaves_under_a_parallel_are_refused_naming_both_nodes_and_the_key(cfg):
    p = DATA / "parallel_heading.yaml"
    track, reorient, scan = (_mark(p, t) for t in ("Track", "Reorient", "Scan"))
    tail = ("both write 'command/yaw_request' and can run in the same tick under node 'Heading' (Parallel)"
            " (only alternatives under a Selector may write the same key)")
    assert check_tree(p, cfg) == [
        f"{reorient}: node 'Reorient' (Reorient) and node 'Track' (Track) at {track} {tail}",
        f"{scan}: node 'Scan' (Scan) and node 'Track' (Track) at {track} {tail}",
    ]
    with pytest.raises(TreeError):
        load_tree(p, BuildContext(config=cfg, reflex_policies={}))


def test_writers_in_different_parallel_branches_are_refused_at_any_depth(cfg):
    p = DATA / "two_yaw_limits.yaml"
    messages = check_tree(p, cfg)
    assert len(messages) == 2, messages
    first, second = _mark(p, "YawRateSaturation", 0), _mark(p, "YawRateSaturation", 1)
    assert messages[0].startswith(
        f"{second}: node 'Reorient limit' (YawRateSaturation) and node 'Heading limit' (YawRateSaturation)"
        f" at {first} both write 'command/yaw_rate' and can run in the same tick under node 'Act' (Parallel)")
    # Reorient sits under its own branch; Track under a Selector in another branch of the Parallel
    assert messages[1].startswith(f"{_mark(p, 'Reorient')}: node 'Reorient' (Reorient) and node 'Track'")
    assert "'command/yaw_request'" in messages[1]


def test_a_sequence_whose_children_overwrite_each_other_is_refused(cfg):
    p = DATA / "sequence_overwrites.yaml"
    (msg,) = check_tree(p, cfg)
    assert msg.startswith(f"{_mark(p, 'Scan')}: node 'Scan' (Scan) and node 'Reorient' (Reorient) at "
                          f"{_mark(p, 'Reorient')} both write 'command/yaw_request'")
    assert "under node 'Turn then scan' (Sequence)" in msg


def test_a_subtree_used_twice_under_a_parallel_writes_every_key_twice(cfg):
    p = DATA / "evade_twice.yaml"
    messages = check_tree(p, cfg)
    written_twice = sorted(re.search(r"writes '([^']+)' twice", m).group(1) for m in messages)
    assert written_twice == ["command/beta", "command/nav", "command/reflex", "command/reflex_plan", "command/skill",
                             "command/v_cmd"]
    assert all("subtree used twice under node 'Act' (Parallel)" in m for m in messages)


def test_a_tree_that_writes_no_velocity_command_is_refused(cfg):
    p = DATA / "no_velocity_command.yaml"
    assert check_tree(p, cfg) == [
        f"{p}:4:3: node 'Turn only' (Sequence): no node in this tree writes 'command/v_cmd',"
        " the planar velocity command (body, m/s) the robot reads"
    ]


def test_the_required_outputs_are_each_reported(tmp_path):
    p = write(tmp_path, """
        root:
          type: Sequence
          children: [{type: TestWriter}, {type: TestLeaf}]
        """)
    assert check_tree(p, CONFIG, outputs={"test/target": "target", "test/other": "other thing"}) == [
        f"{p}:2:3: node 'Sequence' (Sequence): no node in this tree writes 'test/other',"
        " the other thing the robot reads"
    ]
    # by default a tree must write the robot's command (velocity and yaw rate)
    assert [m.split(": ", 1)[1] for m in check_tree(p, CONFIG)] == [
        "node 'Sequence' (Sequence): no node in this tree writes 'command/v_cmd',"
        " the planar velocity command (body, m/s) the robot reads",
        "node 'Sequence' (Sequence): no node in this tree writes 'command/yaw_rate',"
        " the yaw-rate command (rad/s) the robot reads",
    ]


def test_alternatives_under_a_selector_and_a_filtering_decorator_may_share_a_key(tmp_path):
    p = write(tmp_path, """
        root:
          type: Parallel
          children:
            - type: Selector
              children:
                - type: Sequence
                  children: [{type: TestWriter}, {type: TestReader}]
                - type: TestWriter
            - type: Inverter
              child: {type: TestLeaf}
        """)
    assert check_tree(p, CONFIG, outputs=()) == []
    q = write(tmp_path, """
        root:
          type: Sequence
          children:
            - type: TestFilter
              child: {type: TestFilter, child: {type: TestWriter}}
            - type: TestReader
        """, "filter.yaml")
    assert check_tree(q, CONFIG, outputs=()) == []
    r = write(tmp_path, """
        root:
          type: Parallel
          children:
            - type: TestWriter
            - type: Selector
              children: [{type: TestWriter}, {type: TestLeaf}]
        """, "nested.yaml")
    (msg,) = check_tree(r, CONFIG, outputs=())
    assert f"{r}:6:18: node 'TestWriter' (TestWriter) and node 'TestWriter' (TestWriter) at {r}:4:7" in msg


def test_many_problems_all_reported():
    p = str(DATA / "many_problems.yaml")
    assert check_tree(p, CONFIG, outputs=()) == [
        f"{p}:2:1: unknown top-level key 'descripton' (did you mean 'description'?)"
        " (allowed: description, name, extends, root, subtrees)",
        f"{p}:6:13: unknown node type 'TestLef' (did you mean 'TestLeaf'?)",
        f"{p}:9:23: node 'Yaw limit' (TestYawRateSaturation): parameter 'max_rate_rad_s':"
        " expected a number > 0, found -1",
        f"{p}:10:37: node 'TestLeaf' (TestLeaf): parameter 'gain': expected a number >= 0, found 'fast'",
        f"{p}:12:13: unknown subtree 'evdae' (did you mean 'evade'?)",
        f"{p}:13:7: node 'TestLeaf' (TestLeaf) takes no children, found 1",
        f"{p}:18:5: node 'TestLeaf' (TestLeaf): unknown parameter 'gian' (did you mean 'gain'?)",
    ]


# ----------------------------------------------------------------------------- file-level errors


def test_yaml_syntax_error(tmp_path):
    p = write(tmp_path, "root:\n  type: Sequence\n  children: [\n")
    (msg,) = problems(p)
    assert msg.startswith(f"{p}:4:1: YAML error:")


def test_missing_file(tmp_path):
    p = str(tmp_path / "nope.yaml")
    assert problems(p) == [f"{p}: file not found"]


def test_unsafe_tag_refused_and_runs_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = str(DATA / "unsafe_tag.yaml")
    (msg,) = problems(p)
    assert msg.startswith(f"{p}:4:9: YAML error:")
    assert "python/object/apply:os.system" in msg
    assert not os.path.exists(tmp_path / "UNSAFE_TAG_RAN")
    assert check_tree(p, CONFIG, outputs=()) == [msg]


def test_unsafe_tag_on_a_list_runs_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    p = write(tmp_path, """
        root: !!python/object/apply:os.system ["touch UNSAFE_TAG_RAN"]
        """)
    assert len(problems(p)) == 1  # refused (by yamlpos, or as a list that is no node)
    assert not os.path.exists(tmp_path / "UNSAFE_TAG_RAN")


# ----------------------------------------------------------------------------- display


UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}", re.I)


def test_render_tree_readable():
    path = str(DATA / "subtree_twice.yaml")
    text = render_tree(load_tree(path, ctx(), outputs=()))
    lines = text.splitlines()
    assert lines[0] == path and lines[1] == "Two guarded copies of one subtree"
    assert lines[3] == "Main [Sequence]"
    for expected in (
        "├── Write target [TestWriter]",
        "├── First copy [Subtree]",
        "└── guarded [Subtree]",
        "Yaw limit [TestYawRateSaturation]",
        "max_rate_rad_s = 1.5 rad/s  (config $limits.yaw_rate, from config/test.yaml:3:5)",
        f"gain = 2.0 m  (literal at {path}:25:17)",
        "threshold = 0.3  (config beta.threshold, from config/test.yaml:3:5)",
        "memory = false  (default)",
        "Count [TestLeaf]",
        "Read target [TestReader]",
    ):
        assert expected in text, expected
    assert text.count("Count [TestLeaf]") == 2
    assert not UUID.search(text) and "0x" not in text


def test_description_falls_back_to_leading_comment(tmp_path):
    p = write(tmp_path, """
        # Just one leaf,
        # counting.
        root: {type: TestLeaf}
        """)
    tree = load_tree(p, ctx(), outputs=())
    assert tree.description == "Just one leaf, counting."
    assert render_tree(tree).splitlines()[1] == "Just one leaf, counting."


def test_render_types_lists_registered():
    text = render_types()
    assert "TestYawRateSaturation  (decorator: exactly one child)" in text
    assert "max_rate_rad_s [rad/s]: a number > 0; required - yaw-rate limit" in text
    assert "threshold: a number; config beta.threshold - a threshold" in text
    assert "reads: test/target" in text and "writes: test/target" in text
    assert "Sequence  (composite: one or more children)" in text
