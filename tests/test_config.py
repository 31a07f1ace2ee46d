"""Tests of aprebot.config: schema, layered loading, error messages, Config API, rendering."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from aprebot.config import (
    CONSTRAINTS,
    RENAMED,
    SCHEMA,
    Config,
    ConfigError,
    load_config,
    register_renamed,
    register_section,
    render_config,
    render_defaults,
)
from aprebot.config.params import Param
from aprebot.paths import default_config_path

REPO = Path(__file__).resolve().parents[1]
DEFAULT = REPO / "config" / "default.yaml"
SIM = REPO / "config" / "sim.yaml"
TRAIN = REPO / "config" / "train.yaml"
FLAT = {f"{s.name}.{k}": p for s in SCHEMA.values() for k, p in s.params.items()}
#: the keys each shipped defaults file owns, in schema order
OWNED = {path: {f"{s.name}.{k}": s.params[k] for s in SCHEMA.values() for k in s.keys_in(path.name)}
         for path in (DEFAULT, SIM, TRAIN)}
KEY_LINE = re.compile(r"^  (\w+): (.+?)\s+# \[([^\]]+)\] (\S.*)$")


def write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def errors_of(**kwargs) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_config(**kwargs)
    assert str(info.value) == "\n".join(info.value.messages)
    return info.value.messages


def shipped_base(tmp_path: Path, transform=lambda text: text) -> str:
    """A copy of the shipped default.yaml, optionally edited, to use as ``base``."""
    return write(tmp_path, "base.yaml", transform(DEFAULT.read_text(encoding="utf-8")))


@pytest.fixture
def restore_schema():
    saved, constraints, renamed = dict(SCHEMA), list(CONSTRAINTS), dict(RENAMED)
    yield
    SCHEMA.clear()
    SCHEMA.update(saved)
    CONSTRAINTS[:] = constraints
    RENAMED.clear()
    RENAMED.update(renamed)


# ---------------------------------------------------------------- the shipped default.yaml


def test_default_path_is_the_shipped_file():
    assert default_config_path().resolve() == DEFAULT.resolve()


def test_shipped_defaults_load_and_cover_exactly_the_schema():
    cfg = load_config()
    for path, owned in OWNED.items():
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        file_keys = [f"{s}.{k}" for s, body in data.items() for k in body]
        assert file_keys == list(owned), path  # every key it owns, none extra, in schema order
    assert sorted(k for owned in OWNED.values() for k in owned) == sorted(FLAT)  # each key in one file
    assert cfg.keys() == list(FLAT)
    for dotted, param in FLAT.items():
        assert cfg.get(dotted) == param.coerce(param.default), dotted


def test_the_simulator_owns_its_sections_and_part_of_mission():
    sim = set(OWNED[SIM])
    assert {k for k in sim if k.startswith("sim.")} == {k for k in FLAT if k.startswith("sim.")}
    assert {k for k in sim if k.startswith("locomotion.")} == {k for k in FLAT if k.startswith("locomotion.")}
    assert {"mission.recover_speed_m_s", "mission.recover_hold_s", "mission.video_fps"} <= sim
    assert "mission.stale_odometry_s" in OWNED[DEFAULT]  # the mission loop's own limit is the runtime's
    assert not any(k.startswith(("sim.", "locomotion.")) for k in OWNED[DEFAULT])


@pytest.mark.parametrize("path", [DEFAULT, SIM, TRAIN], ids=["default.yaml", "sim.yaml", "train.yaml"])
def test_every_key_line_of_the_defaults_has_unit_comment(path):
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0].startswith("#")
    header = "\n".join(line for line in lines[:12] if line.startswith("#"))
    assert "--config" in header and "--set" in header and "validated" in header
    section = None
    seen = []
    for i, line in enumerate(lines):
        if re.match(r"^\w+:", line):
            section = line[:-1]
            assert lines[i - 1].startswith("# "), f"no comment line above section {section}"
            continue
        if line.startswith("  "):
            m = KEY_LINE.match(line)
            assert m, f"line {i + 1} lacks '# [unit] description': {line!r}"
            dotted = f"{section}.{m.group(1)}"
            assert m.group(3) == FLAT[dotted].unit, dotted
            assert m.group(4) == FLAT[dotted].description, dotted
            seen.append(dotted)
    assert seen == list(OWNED[path])


@pytest.mark.parametrize("path", [DEFAULT, SIM, TRAIN], ids=["default.yaml", "sim.yaml", "train.yaml"])
def test_render_defaults_matches_shipped_file(path):
    assert render_defaults(path.name) == path.read_text(encoding="utf-8")


def test_default_source_points_at_the_value(monkeypatch):
    monkeypatch.chdir(REPO)
    cfg = load_config()
    src = cfg.source("threat.gamma")
    m = re.fullmatch(r"config/default\.yaml:(\d+):(\d+)", src)
    assert m, src
    line = DEFAULT.read_text(encoding="utf-8").splitlines()[int(m.group(1)) - 1]
    assert line[int(m.group(2)) - 1:].startswith("2.0")
    assert line.lstrip().startswith("gamma:")


# ---------------------------------------------------------------- file errors


def test_unknown_key_names_file_line_col_and_suggests(tmp_path):
    f = write(tmp_path, "mine.yaml", "# mine\nthreat:\n  gamma: 3.0\n  alhpa: 0.3\n")
    assert errors_of(files=[f]) == [f"{f}:4:3: unknown key 'threat.alhpa' (did you mean 'threat.alpha'?)"]


def test_unknown_key_without_close_match_has_no_suggestion(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  zzzzzz: 1\n")
    assert errors_of(files=[f]) == [f"{f}:2:3: unknown key 'threat.zzzzzz'"]


def test_unknown_section(tmp_path):
    f = write(tmp_path, "mine.yaml", "thret:\n  alpha: 0.3\n")
    assert errors_of(files=[f]) == [f"{f}:1:1: unknown section 'thret' (did you mean 'threat'?)"]


@pytest.mark.parametrize(
    "line, col, message",
    [
        ("  alpha: 1.5", 10, "threat.alpha: expected a number in [0, 1], found 1.5"),
        ("  alpha: abc", 10, "threat.alpha: expected a number in [0, 1], found 'abc'"),
        ("  alpha: ~", 10, "threat.alpha: expected a number in [0, 1], found null"),
        ("  gamma: 0.5", 10, "threat.gamma: expected a number >= 1, found 0.5"),
        ("  r_safe_m: 0", 13, "threat.r_safe_m: expected a number > 0, found 0"),
        ("  r_safe_m: .inf", 13, "threat.r_safe_m: expected a number > 0, found inf"),
    ],
)
def test_wrong_type_or_range_in_threat(tmp_path, line, col, message):
    f = write(tmp_path, "mine.yaml", f"# mine\nthreat:\n  epsilon_m: 0.1\n{line}\n")
    assert errors_of(files=[f]) == [f"{f}:4:{col}: {message}"]


@pytest.mark.parametrize(
    "text, message",
    [
        ("beta:\n  schedule: smoth\n",
         "2:13: beta.schedule: expected one of 'smoothstep', 'linear', found 'smoth'"
         " (did you mean 'smoothstep'?)"),
        ("target:\n  switch_ticks: 2.5\n",
         "2:17: target.switch_ticks: expected an integer in [1, 1000], found 2.5"),
        ("target:\n  switch_ticks: 0\n",
         "2:17: target.switch_ticks: expected an integer in [1, 1000], found 0"),
        ("logging:\n  json: 1\n", "2:9: logging.json: expected a boolean, found 1"),
        ("reorient:\n  max_yaw_rate_rad_s: 7\n",
         "2:23: reorient.max_yaw_rate_rad_s: expected a number in (0, 6], found 7"),
        ("reflex:\n  policy: [a]\n", "2:11: reflex.policy: expected a string, found a list of 1"),
    ],
)
def test_wrong_type_choice_int_bool(tmp_path, text, message):
    f = write(tmp_path, "mine.yaml", text)
    assert errors_of(files=[f]) == [f"{f}:{message}"]


def test_exponent_without_dot_gets_a_hint(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  epsilon_m: 1e-3\n")
    (msg,) = errors_of(files=[f])
    assert msg.startswith(f"{f}:2:14: threat.epsilon_m: expected a number > 0, found '1e-3'")
    assert "1.0e-3" in msg
    # and the spelling the hint suggests is accepted
    g = write(tmp_path, "ok.yaml", "threat:\n  epsilon_m: 1.0e-3\n")
    assert load_config(files=[g]).get("threat.epsilon_m") == pytest.approx(1e-3)


def test_section_not_a_mapping(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat: 0.5\n")
    assert errors_of(files=[f]) == [f"{f}:1:9: section 'threat' must be a mapping of keys, found 0.5"]


def test_top_level_not_a_mapping(tmp_path):
    f = write(tmp_path, "mine.yaml", "- a\n- b\n")
    assert errors_of(files=[f]) == [f"{f}:1:1: top level must be a mapping of sections, found a list of 2"]


def test_empty_overlay_and_commented_out_section_change_nothing(tmp_path):
    empty = write(tmp_path, "empty.yaml", "# nothing yet\n")
    nulls = write(tmp_path, "nulls.yaml", "threat:\n  # alpha: 0.9\n")
    assert load_config(files=[empty, nulls]) == load_config()


def test_empty_base_is_refused(tmp_path):
    base = write(tmp_path, "base.yaml", "# nothing\n")
    (msg,) = errors_of(base=base)
    assert msg == f"{base}:1:1: top level must be a mapping of sections, found an empty document"


def test_missing_key_in_base(tmp_path):
    base = shipped_base(tmp_path, lambda t: re.sub(r"(?m)^  gamma:.*\n", "", t))
    assert errors_of(base=base) == [
        f"{base}: missing key 'threat.gamma' ([-] exponent of the proximity prior)"
    ]


def test_missing_key_in_base_is_reported_even_if_an_overlay_sets_it(tmp_path):
    base = shipped_base(tmp_path, lambda t: re.sub(r"(?m)^  gamma:.*\n", "", t))
    f = write(tmp_path, "mine.yaml", "threat:\n  gamma: 2.0\n")
    assert errors_of(base=base, files=[f]) == [
        f"{base}: missing key 'threat.gamma' ([-] exponent of the proximity prior)"
    ]


def test_missing_key_shown_relative_to_cwd(tmp_path, monkeypatch):
    (tmp_path / "config").mkdir()
    base = shipped_base(tmp_path / "config", lambda t: re.sub(r"(?m)^  gamma:.*\n", "", t))
    monkeypatch.chdir(tmp_path)
    assert errors_of(base=base) == [
        "config/base.yaml: missing key 'threat.gamma' ([-] exponent of the proximity prior)"
    ]


def test_overlay_may_be_partial_but_base_value_errors_are_not_also_missing(tmp_path):
    base = shipped_base(tmp_path, lambda t: t.replace("  alpha: 0.5", "  alpha: 2"))
    (msg,) = errors_of(base=base)
    assert re.fullmatch(re.escape(base) + r":\d+:10: threat\.alpha: expected a number in \[0, 1\], found 2", msg)


def test_yaml_syntax_error_has_file_line_col(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  alpha: [0.3\n")
    (msg,) = errors_of(files=[f])
    assert re.match(re.escape(f) + r":\d+:\d+: YAML error", msg), msg


def test_duplicate_key_is_refused(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  alpha: 0.1\n  alpha: 0.2\n")
    (msg,) = errors_of(files=[f])
    assert msg.startswith(f"{f}:3:3: ") and "duplicate key 'alpha'" in msg


def test_missing_file(tmp_path):
    missing = str(tmp_path / "nope.yaml")
    assert errors_of(files=[missing]) == [f"{missing}: file not found"]


def test_unsafe_tag_is_refused_and_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    f = write(tmp_path, "evil.yaml",
              f'threat:\n  alpha: !!python/object/apply:os.system ["touch {marker}"]\n')
    (msg,) = errors_of(files=[f])
    assert msg.startswith(f"{f}:2:10: YAML error: ") and "python/object/apply:os.system" in msg
    # a tag on a mapping, and a tag on a list where a list is wanted, are refused too
    g = write(tmp_path, "evil2.yaml", "beta: !!python/object:os.Foo {threat_low: 0.1}\n")
    (msg,) = errors_of(files=[g])
    assert msg.startswith(f"{g}:1:7: YAML error: ") and "python/object:os.Foo" in msg
    with pytest.raises(ConfigError):
        load_config(sets=[f'threat.alpha=!!python/object/apply:os.system ["touch {marker}"]'])
    assert not marker.exists()


# ---------------------------------------------------------------- --set


def test_set_messages():
    assert errors_of(sets=["threat.alpha=1.5"]) == [
        "--set threat.alpha=1.5: threat.alpha: expected a number in [0, 1], found 1.5"
    ]
    assert errors_of(sets=["threat.alhpa=0.3"]) == [
        "--set threat.alhpa=0.3: unknown key 'threat.alhpa' (did you mean 'threat.alpha'?)"
    ]
    for bad in ["foo", "=3", "threat=3", "threat.=3", ".alpha=3"]:
        assert errors_of(sets=[bad]) == [f"--set {bad}: expected dotted.key=value"]


def test_set_unparsable_value():
    (msg,) = errors_of(sets=["threat.alpha=[0.3"])
    assert msg.startswith("--set threat.alpha=[0.3: threat.alpha: cannot read value '[0.3' as YAML")


def test_set_values_are_read_as_yaml():
    cfg = load_config(sets=["logging.json=true", "logging.level=info", "threat.gamma=3",
                            "reflex.policy=my_policy", "threat.alpha = 0.25"])
    assert cfg.get("logging.json") is True
    assert cfg.get("logging.level") == "info"
    assert cfg.get("reflex.policy") == "my_policy"
    assert cfg.get("threat.alpha") == 0.25
    assert cfg.source("threat.alpha") == "--set threat.alpha = 0.25"
    gamma = cfg.get("threat.gamma")
    assert gamma == 3.0 and type(gamma) is float


def test_all_problems_are_collected_together(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  alhpa: 0.3\n  gamma: 0\nthret: {}\n")
    missing = str(tmp_path / "nope.yaml")
    msgs = errors_of(files=[f, missing], sets=["foo", "threat.alpha=2"])
    assert msgs == [
        f"{f}:2:3: unknown key 'threat.alhpa' (did you mean 'threat.alpha'?)",
        f"{f}:3:10: threat.gamma: expected a number >= 1, found 0",
        f"{f}:4:1: unknown section 'thret' (did you mean 'threat'?)",
        f"{missing}: file not found",
        "--set foo: expected dotted.key=value",
        "--set threat.alpha=2: threat.alpha: expected a number in [0, 1], found 2",
    ]


# ---------------------------------------------------------------- layering and values


def test_overlay_order_files_then_sets(tmp_path):
    a = write(tmp_path, "a.yaml", "threat:\n  alpha: 0.2\n  gamma: 3\n")
    b = write(tmp_path, "b.yaml", "threat:\n  alpha: 0.3\n")
    cfg = load_config(files=[a, b])
    assert cfg.get("threat.alpha") == 0.3 and cfg.source("threat.alpha") == f"{b}:2:10"
    assert cfg.get("threat.gamma") == 3.0 and cfg.source("threat.gamma") == f"{a}:3:10"
    assert load_config(files=[b, a]).get("threat.alpha") == 0.2
    cfg = load_config(files=[a, b], sets=["threat.alpha=0.4", "threat.alpha=0.45"])
    assert cfg.get("threat.alpha") == 0.45
    assert cfg.source("threat.alpha") == "--set threat.alpha=0.45"


def test_ints_are_stored_as_floats_where_floats_are_wanted(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  gamma: 3\ntarget:\n  switch_ticks: 5\n")
    cfg = load_config(files=[f])
    assert type(cfg.get("threat.gamma")) is float and cfg.get("threat.gamma") == 3.0
    assert type(cfg.get("target.switch_ticks")) is int and cfg.get("target.switch_ticks") == 5
    assert all(type(cfg.get(k)) is float for k, p in FLAT.items() if p.type is float)


# ---------------------------------------------------------------- cross-field constraints

VIOLATIONS = {
    "beta.threat_low < beta.threat_high": ("beta.threat_low", "1.2"),
    "retreat.k_r_min_m_s <= retreat.k_r_max_m_s": ("retreat.k_r_min_m_s", "1.1"),
    "target.release_threat <= target.engage_threat": ("target.release_threat", "0.06"),
    "ttc_rule.reflex_ttc_s < ttc_rule.retreat_ttc_s": ("ttc_rule.reflex_ttc_s", "3.0"),
    "ttc_rule.retreat_ttc_s <= ttc_rule.engage_ttc_s": ("ttc_rule.engage_ttc_s", "2.9"),
    "retreat.threat_off <= retreat.threat_on": ("retreat.threat_off", "0.2"),
    "retreat.still_speed_m_s < retreat.moving_speed_m_s": ("retreat.still_speed_m_s", "0.7"),
    "retreat.standoff_hysteresis_m <= retreat.standoff_m": ("retreat.standoff_hysteresis_m", "1.6"),
    "ttc_rule.retreat_ttc_s <= ttc_rule.retreat_off_ttc_s": ("ttc_rule.retreat_off_ttc_s", "2.5"),
    "lidar_tracking.ground_cut_m < lidar_tracking.roi_height_m": ("lidar_tracking.roi_height_m", "0.1"),
    "lidar_tracking.radius_min_m <= lidar_tracking.radius_max_m": ("lidar_tracking.radius_max_m", "0.04"),
    "lidar_tracking.dbscan_eps_m < lidar_tracking.max_cluster_size_m": ("lidar_tracking.max_cluster_size_m", "0.25"),
}


def test_constraint_list_is_the_documented_one():
    assert {f"{a} {op} {b}" for a, op, b in CONSTRAINTS} == set(VIOLATIONS)


@pytest.mark.parametrize("rule", sorted(VIOLATIONS))
def test_cross_field_constraint_names_both_keys_and_the_later_source(rule):
    a, op, b = rule.split()
    key, value = VIOLATIONS[rule]
    other = b if key == a else a
    defaults = load_config()
    msgs = errors_of(sets=[f"{key}={value}"])
    # the ttc chain may break a second link; the rule under test must be among the messages
    expected_body = {
        a: f"{a} ({value})" if key == a else f"{a} ({defaults.get(a)!r}, from {defaults.source(a)})",
        b: f"{b} ({value})" if key == b else f"{b} ({defaults.get(b)!r}, from {defaults.source(b)})",
    }
    expected = f"--set {key}={value}: {expected_body[a]} must be {op} {expected_body[b]}"
    assert expected in msgs, msgs
    assert other in expected


def test_constraint_from_a_file_uses_the_file_mark(tmp_path):
    f = write(tmp_path, "mine.yaml", "beta:\n  threat_high: 0.2\n")
    defaults = load_config()
    assert errors_of(files=[f]) == [
        f"{f}:2:16: beta.threat_low (0.25, from {defaults.source('beta.threat_low')})"
        f" must be < beta.threat_high (0.2)"
    ]


def test_constraints_allow_equality_only_where_stated():
    cfg = load_config(sets=["retreat.k_r_min_m_s=1.0", "target.release_threat=0.05",
                            "ttc_rule.retreat_ttc_s=5.0", "ttc_rule.retreat_off_ttc_s=5.0"])
    assert cfg.get("retreat.k_r_min_m_s") == cfg.get("retreat.k_r_max_m_s")
    assert errors_of(sets=["beta.threat_low=1.2"])  # strict
    assert errors_of(sets=["ttc_rule.reflex_ttc_s=3.0"])  # strict


def test_constraint_is_checked_across_layers_and_can_be_repaired_later(tmp_path):
    f = write(tmp_path, "mine.yaml", "beta:\n  threat_low: 1.5\n")
    cfg = load_config(files=[f], sets=["beta.threat_high=2.0"])
    assert cfg.get("beta.threat_low") == 1.5 and cfg.get("beta.threat_high") == 2.0


def test_rejected_value_does_not_also_trigger_a_constraint(tmp_path):
    assert errors_of(sets=["beta.threat_high=-1"]) == [
        "--set beta.threat_high=-1: beta.threat_high: expected a number > 0, found -1"
    ]
    # the refused threat_high was meant to lift the bound: no second, spurious message
    f = write(tmp_path, "mine.yaml", "beta:\n  threat_low: 1.5\n")
    assert errors_of(files=[f], sets=["beta.threat_high=abc"]) == [
        "--set beta.threat_high=abc: beta.threat_high: expected a number > 0, found 'abc'"
    ]


# ---------------------------------------------------------------- the Config object


def test_config_access_and_did_you_mean():
    cfg = load_config()
    assert cfg.threat.alpha == cfg.get("threat.alpha") == 0.5
    assert cfg.threat["gamma"] == 2.0
    assert cfg.has("threat.alpha") and not cfg.has("threat.alhpa") and not cfg.has("threat")
    with pytest.raises(KeyError) as info:
        cfg.get("threat.alhpa")
    assert str(info.value) == "unknown key 'threat.alhpa' (did you mean 'threat.alpha'?)"
    with pytest.raises(AttributeError, match=r"unknown section 'thret' \(did you mean 'threat'\?\)"):
        cfg.thret
    with pytest.raises(AttributeError, match=r"unknown key 'threat.alhpa' \(did you mean 'threat.alpha'\?\)"):
        cfg.threat.alhpa
    with pytest.raises(KeyError):
        cfg.source("nope.nope")
    p = cfg.param("reorient.k_psi")
    assert isinstance(p, Param) and p.unit == "rad/s per rad"


def test_config_is_immutable():
    cfg = load_config()
    with pytest.raises(AttributeError):
        cfg.threat = None
    with pytest.raises(AttributeError):
        cfg.threat.alpha = 0.9
    with pytest.raises(TypeError):
        cfg._values["threat.alpha"] = 0.9  # even the private store is a read-only mapping
    assert cfg.threat.alpha == 0.5


def test_sections_are_typed_frozen_dataclasses():
    import dataclasses
    import pickle

    cfg = load_config()
    threat = cfg.threat
    assert dataclasses.is_dataclass(threat) and type(threat).__name__ == "ThreatSettings"
    assert type(threat).__doc__ == SCHEMA["threat"].description
    assert [f.name for f in dataclasses.fields(threat)] == list(SCHEMA["threat"].params)
    assert dataclasses.fields(threat)[0].type is float and dataclasses.fields(threat)[0].metadata["param"].unit == "-"
    assert type(cfg.threat) is type(load_config().threat)  # generated once per section
    for section in cfg.sections():  # every value is the one get() gives
        body = getattr(cfg, section)
        assert {f.name: getattr(body, f.name) for f in dataclasses.fields(body)} == {
            k.split(".", 1)[1]: cfg.get(k) for k in cfg.keys() if k.split(".", 1)[0] == section}
    with pytest.raises(dataclasses.FrozenInstanceError):
        threat.alpha = 0.9
    changed = dataclasses.replace(threat, alpha=0.25)
    assert changed.alpha == 0.25 and changed.gamma == threat.gamma and threat.alpha == 0.5
    assert pickle.loads(pickle.dumps(threat)) == threat and pickle.loads(pickle.dumps(cfg)) == cfg
    assert pickle.loads(pickle.dumps(cfg)).threat == threat and hash(changed) != hash(threat)
    assert "alpha" in threat and "alhpa" not in threat


def test_to_dict_is_plain_and_matches_the_file():
    cfg = load_config()
    d = cfg.to_dict()
    files = {}
    for path in (DEFAULT, SIM, TRAIN):  # the runtime's file, then the simulator's (which adds to `mission`), training's
        for section, body in yaml.safe_load(path.read_text(encoding="utf-8")).items():
            files.setdefault(section, {}).update(body)
    assert d == files
    d["threat"]["alpha"] = 0.9  # a copy: the config does not change
    assert cfg.threat.alpha == 0.5


def test_with_sets_returns_a_changed_copy():
    cfg = load_config()
    new = cfg.with_sets(["threat.alpha=0.4"])
    assert new.threat.alpha == 0.4 and new.source("threat.alpha") == "--set threat.alpha=0.4"
    assert cfg.threat.alpha == 0.5 and new.source("threat.gamma") == cfg.source("threat.gamma")
    assert isinstance(new, Config) and new != cfg and cfg.with_sets([]) == cfg
    with pytest.raises(ConfigError) as info:
        cfg.with_sets(["threat.alhpa=0.3", "beta.threat_low=2"])
    assert info.value.messages[0] == (
        "--set threat.alhpa=0.3: unknown key 'threat.alhpa' (did you mean 'threat.alpha'?)"
    )
    assert info.value.messages[1].startswith("--set beta.threat_low=2: beta.threat_low (2.0) must be <")


# ---------------------------------------------------------------- render_config


def test_render_config_round_trips_and_names_sources(tmp_path):
    f = write(tmp_path, "mine.yaml", "threat:\n  gamma: 3\n")
    cfg = load_config(files=[f], sets=["threat.alpha=0.4", "threat.epsilon_m=0.00001"])
    text = render_config(cfg)
    assert yaml.safe_load(text) == cfg.to_dict()
    lines = {}
    for line in text.splitlines():
        if m := KEY_LINE.match(line):
            lines.setdefault(m.group(1), line)  # the first section's (threat.gamma, not train_omni.gamma)
    assert lines["alpha"].endswith(
        "# [-] weight of the closing-speed term against the proximity prior "
        "(from --set threat.alpha=0.4)"
    )
    assert lines["gamma"].endswith(f"(from {f}:2:10)")
    assert lines["k_psi"].endswith(f"(from {cfg.source('reorient.k_psi')})")
    assert len(lines) == len({k.split(".")[1] for k in FLAT})


# ---------------------------------------------------------------- register_section


def test_register_section_identical_is_noop_different_raises(restore_schema):
    threat = SCHEMA["threat"]
    register_section("threat", threat.description, list(threat.params.values()))
    assert SCHEMA["threat"] == threat
    with pytest.raises(ValueError, match="already registered"):
        register_section("threat", "other text", list(threat.params.values()))
    with pytest.raises(ValueError):
        register_section("keys", "clashes with Config.keys", [])
    with pytest.raises(ValueError, match="default"):
        register_section("bad", "bad default", [Param("x", float, 2.0, lo=0, hi=1)])


def test_a_renamed_key_is_refused_with_its_new_name(tmp_path, restore_schema):
    register_renamed("threat.old_alpha", "threat.alpha")
    register_renamed("threat.old_alpha", "threat.alpha")  # the same pair again: a no-op
    with pytest.raises(ValueError, match="already renamed"):
        register_renamed("threat.old_alpha", "threat.gamma")
    with pytest.raises(ValueError, match="declared key"):
        register_renamed("threat.gamma", "threat.alpha")
    with pytest.raises(ValueError, match="was renamed"):
        register_section("threat", "a renamed key declared again", [Param("old_alpha", float, 0.5)])
    register_renamed("gone.key_m", "threat.r_safe_m")  # a section that is gone altogether
    f = write(tmp_path, "mine.yaml", "threat:\n  old_alpha: 0.3\ngone:\n  key_m: 1.0\n  other: 2\n")
    assert errors_of(files=[f]) == [
        f"{f}:2:3: threat.old_alpha was renamed: use threat.alpha",
        f"{f}:4:3: gone.key_m was renamed: use threat.r_safe_m",
        f"{f}:5:3: unknown key 'gone.other'",
    ]
    assert errors_of(sets=["threat.old_alpha=0.3"]) == [
        "--set threat.old_alpha=0.3: threat.old_alpha was renamed: use threat.alpha"]
    cfg = load_config()
    with pytest.raises(KeyError, match="threat.old_alpha was renamed: use threat.alpha"):
        cfg.get("threat.old_alpha")


def test_every_renamed_key_names_a_declared_key():
    for old, new in RENAMED.items():
        assert new in FLAT and old not in FLAT, (old, new)


def test_registered_section_is_required_in_base_and_loaded(tmp_path, restore_schema):
    register_section("extra", "simulation settings", [
        Param("dt_s", float, 0.02, "s", "simulation step", lo=0, lo_open=True),
        Param("spawn_m", list, [1.0, 2.0], "m", "spawn point", length=2),
    ])
    base = shipped_base(tmp_path)
    assert errors_of(base=base) == [
        f"{base}: missing key 'extra.dt_s' ([s] simulation step)",
        f"{base}: missing key 'extra.spawn_m' ([m] spawn point)",
    ]
    base = shipped_base(tmp_path, lambda t: t + "extra:\n  dt_s: 0.01\n  spawn_m: [3, 4]\n")
    cfg = load_config(base=base, sets=["extra.spawn_m=[5, 6.5]"])
    assert cfg.extra.dt_s == 0.01
    assert cfg.get("extra.spawn_m") == (5.0, 6.5) and cfg.to_dict()["extra"]["spawn_m"] == [5.0, 6.5]
    assert errors_of(base=base, sets=["extra.spawn_m=[1]"]) == [
        "--set extra.spawn_m=[1]: extra.spawn_m: expected a list of 2 numbers, found a list of 1"
    ]
    assert "extra:" in render_defaults() and "# [s] simulation step" in render_defaults()


def test_a_section_can_be_extended_from_another_defaults_file(tmp_path, restore_schema, monkeypatch):
    """A wing adds keys to a runtime section; they live in (and are required of) its own file."""
    register_section("threat", "the wing's part of threat", [Param("wing_gain", float, 0.5, "-", "a wing's key")],
                     defaults="wing.yaml")
    assert list(SCHEMA["threat"].params)[-1] == "wing_gain"
    assert SCHEMA["threat"].keys_in("wing.yaml") == ["wing_gain"]
    assert "wing_gain" not in render_defaults() and "wing_gain: 0.5" in render_defaults("wing.yaml")
    assert "# the wing's part of threat" in render_defaults("wing.yaml")
    with pytest.raises(ValueError, match="already registered"):
        register_section("threat", "x", [Param("wing_gain", float, 0.7, "-", "changed")], defaults="wing.yaml")
    home = tmp_path / "home"
    (home / "config").mkdir(parents=True)
    (home / "config" / "default.yaml").write_text(DEFAULT.read_text(encoding="utf-8"), encoding="utf-8")
    (home / "config" / "sim.yaml").write_text(SIM.read_text(encoding="utf-8"), encoding="utf-8")
    (home / "config" / "train.yaml").write_text(TRAIN.read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.setenv("APREBOT_HOME", str(home))
    (msg,) = errors_of()
    assert "wing.yaml" in msg and msg.endswith("file not found"), msg
    (home / "config" / "wing.yaml").write_text(render_defaults("wing.yaml"), encoding="utf-8")
    assert load_config().get("threat.wing_gain") == 0.5


def test_dormant_keys_are_checked_but_not_loaded(tmp_path, monkeypatch):
    """A wing whose extra is not installed: its keys may be set (and are checked), its defaults
    file is not needed, and they are not in the effective config."""
    from aprebot.config import schema

    dormant = {k for k in FLAT if k.startswith("sim.") or k in OWNED[SIM]}
    monkeypatch.setattr(schema, "_DORMANT", dormant)
    home = tmp_path / "home"
    (home / "config").mkdir(parents=True)
    (home / "config" / "default.yaml").write_text(DEFAULT.read_text(encoding="utf-8"), encoding="utf-8")
    (home / "config" / "train.yaml").write_text(TRAIN.read_text(encoding="utf-8"), encoding="utf-8")
    monkeypatch.setenv("APREBOT_HOME", str(home))  # no sim.yaml there
    f = write(tmp_path, "mine.yaml", "sim:\n  fall_height_m: 0.2\nthreat:\n  gamma: 3.0\n")
    cfg = load_config(files=[f], sets=["sim.odom_drift_m_per_m=0.01"])
    assert cfg.threat.gamma == 3.0 and not cfg.has("sim.fall_height_m") and "sim" not in cfg.sections()
    assert cfg.has("mission.stale_odometry_s") and not cfg.has("mission.video_fps")
    assert errors_of(files=[f], sets=["sim.fall_height_m=7"]) == [
        "--set sim.fall_height_m=7: sim.fall_height_m: expected a number in [0, 1], found 7"]
    assert errors_of(sets=["sim.fall_heigth_m=0.2"])[0].endswith("(did you mean 'sim.fall_height_m'?)")



def test_a_settings_module_that_cannot_be_imported_is_named(monkeypatch):
    """A stale install (an entry point naming a module that is gone) says what and how to fix it."""
    import importlib.metadata

    from aprebot.config import schema

    ep = importlib.metadata.EntryPoint("gone", "aprebot.no_such_settings", schema.ENTRY_POINT_GROUP)
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [ep])
    monkeypatch.setattr(schema, "_DISCOVERED", False)
    with pytest.raises(RuntimeError, match=r"'gone' \(aprebot\.no_such_settings.*cannot be imported.*reinstall"):
        schema.discover()


def test_no_installed_sections_at_all_is_a_clear_error(monkeypatch):
    import importlib.metadata

    from aprebot.config import schema

    monkeypatch.setattr(importlib.metadata, "entry_points", lambda group: [])
    monkeypatch.setattr(schema, "_DISCOVERED", False)
    with pytest.raises(RuntimeError, match="pip install -e"):
        schema.discover()
