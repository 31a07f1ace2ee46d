"""Hostile files cannot hurt the host (bounded parsing and file robustness):
YAML aliases are refused in every kind of project file and in a recording's embedded config and
tree; a recording with a damaged chunk is read past it; a resumed campaign checks its rows; a
folder that is not a bag and a broken tree are refused before anything is made."""

from __future__ import annotations

import io
import json
import math
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from aprebot.cli.main import main
from aprebot.config import ConfigError, load_config
from aprebot.config.yamlpos import MAX_DEPTH, YamlFileError, load_yaml_file, load_yaml_text

from recordings import TREE, write_recording

REPO = Path(__file__).resolve().parents[1]


def billion_laughs(top: str = "lol") -> str:
    """The classic: nine levels of nine aliases each (9^9 leaves) in 350 bytes."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for k in range(1, 9):
        name, prev = "abcdefghi"[k], "abcdefghi"[k - 1]
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + f"\n{top}: *i\n"


def _bounded(fn, seconds: float = 2.0, megabytes: float = 20.0):
    """Run ``fn``; assert it took under ``seconds`` and allocated under ``megabytes`` at peak."""
    tracemalloc.start()
    start = time.perf_counter()
    try:
        result = fn()
    finally:
        wall = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert wall < seconds, f"took {wall:.2f} s"
    assert peak < megabytes * 1e6, f"peak {peak / 1e6:.1f} MB"
    return result


# ------------------------------------------------------------------------------------ YAML


def test_the_billion_laughs_file_is_a_few_hundred_bytes_of_a_billion_values():
    import yaml

    assert len(billion_laughs().encode()) < 400
    leaf = yaml.compose(billion_laughs()).value[-1][1]  # PyYAML composes it as a graph: cheap
    for _ in range(8):
        assert len(leaf.value) == 9
        leaf = leaf.value[0]


@pytest.mark.parametrize("text, where, words", [
    (billion_laughs(), "1:4", "anchor '&a'"),
    ("a: &a [*a]\n", "1:4", "anchor '&a'"),  # an alias cycle
    ("base: {x: 1}\nother:\n  <<: *base\n", "3:7", "alias '*base'"),  # a merge of an alias
    ("x: *nowhere\n", "1:4", "alias '*nowhere'"),
    ("[" * 200 + "]" * 200, f"1:{MAX_DEPTH + 1}", f"deeper than {MAX_DEPTH}"),
    ("- " * 200 + "x\n", f"1:{2 * MAX_DEPTH + 1}", f"deeper than {MAX_DEPTH}"),
    ("a: !!float abc\n", "1:4", "cannot read 'abc' as float"),
    ("a: !!bool maybe\n", "1:4", "as bool"),
    ("a: !!timestamp 2020-99-99\n", "1:4", "as timestamp"),
    ("a: " + "7" * 5000 + "\n", "1:4", "as int"),
    ("? " + "9" * 5000 + "\n: 1\n", "1:3", "as int"),  # in a key too
])
def test_refused_yaml_is_one_located_line_fast(text, where, words):
    with pytest.raises(YamlFileError) as info:
        _bounded(lambda: load_yaml_text(text, "f.yaml"))
    msg = str(info.value)
    assert msg.startswith(f"f.yaml:{where}: ") and words in msg and "\n" not in msg, msg


def test_too_many_values_and_too_large_files_are_refused(tmp_path, monkeypatch):
    import aprebot.config.yamlpos as yp

    monkeypatch.setattr(yp, "MAX_NODES", 1000)  # the mechanism; the real bound is 50,000
    with pytest.raises(YamlFileError, match=r"f\.yaml:1:2000: YAML error: more than 1000 values"):
        load_yaml_text("[" + "1," * 5000 + "]", "f.yaml")
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * (9 << 20))
    with pytest.raises(YamlFileError, match=r"big\.yaml: larger than 8 MiB"):
        _bounded(lambda: load_yaml_file(big), megabytes=40)


def test_no_shipped_yaml_uses_anchors_or_aliases_and_each_loads():
    """Why refusing aliases outright costs nothing: no shipped file uses one."""
    import yaml

    files = [p for d in ("config", "trees", "tests/data") for p in sorted((REPO / d).rglob("*.yaml"))
             if "fuzz" not in p.parts]  # tests/data/fuzz holds the fuzzer's damaged inputs, on purpose
    assert len(files) > 25
    for f in files:
        events = list(yaml.parse(f.read_text(encoding="utf-8")))
        assert not any(isinstance(e, yaml.AliasEvent) or getattr(e, "anchor", None) for e in events), f
        if f.name != "unsafe_tag.yaml":  # that one is refused for its !!python tag, on purpose
            load_yaml_file(f)


@pytest.mark.integration
def test_every_kind_of_project_file_refuses_aliases(tmp_path, capsys, cfg):
    bad = tmp_path / "laughs.yaml"
    bad.write_text(billion_laughs())
    # config overlay
    with pytest.raises(ConfigError, match=r"laughs\.yaml:1:4: YAML error: anchor '&a'"):
        _bounded(lambda: load_config(files=[bad]), megabytes=60)
    # tree
    from aprebot.decision.tree.loader import check_tree

    problems = _bounded(lambda: check_tree(bad, cfg), megabytes=60)
    assert len(problems) == 1 and "laughs.yaml:1:4" in problems[0] and "anchor" in problems[0]
    # scenario and suites file
    from aprebot_sim.scenarios.catalog import ScenarioError, list_suites, load_scenario

    with pytest.raises(ScenarioError, match="anchor '&a'"):
        load_scenario(bad)
    scenes = tmp_path / "scenarios"
    scenes.mkdir()
    (scenes / "suites.yaml").write_text(billion_laughs())
    with pytest.raises(ScenarioError, match=r"suites\.yaml:1:4: YAML error: anchor"):
        list_suites(scenes)
    # --set value
    with pytest.raises(ConfigError, match=r"--set threat\.alpha=&a \[\*a\]: threat\.alpha: .*anchor '&a'"):
        load_config(sets=["threat.alpha=&a [*a]"])
    # the CLI: exit 2, one line per problem, no internal error
    for argv in (["config", "check", str(bad)], ["tree", "validate", str(bad)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "laughs.yaml:1:4" in err and "internal error" not in err and "Traceback" not in err


def _recording_with(tmp_path: Path, **meta) -> Path:
    """A short synthetic recording whose metadata has ``meta`` in place of the run's."""
    return write_recording(tmp_path / "run.mcap", ticks=20, meta=meta)


@pytest.mark.integration
def test_a_recordings_embedded_config_and_tree_go_through_the_same_loader(tmp_path, capsys):
    rec = _recording_with(tmp_path, config_yaml=billion_laughs())
    rc = _bounded(lambda: main(["replay", str(rec), "--out", str(tmp_path / "a")]), seconds=20, megabytes=200)
    err = capsys.readouterr().err
    assert rc == 2 and "recorded_config.yaml:1:4: YAML error: anchor '&a'" in err and "internal error" not in err
    rec = _recording_with(tmp_path, tree_yaml="root: &r {type: Sequence, children: [*r]}\n",
                          tree_path=str(tmp_path / "gone.yaml"))
    rc = main(["replay", str(rec), "--out", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert rc == 2 and "recorded_tree.yaml:1:7: YAML error: anchor '&r'" in err and "internal error" not in err


def test_the_rerun_views_radius_reads_the_recorded_config_bounded():
    from aprebot.view.rerun_view import robot_radius_of

    assert _bounded(lambda: robot_radius_of({"config_yaml": billion_laughs()})) == 0.35
    assert robot_radius_of({"config_yaml": "robot: {radius_m: 0.5}\n"}) == 0.5


# ------------------------------------------------------------------------------ recordings


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """100 ticks in ~45 chunks, lz4 (the recorder's default)."""
    return write_recording(tmp_path_factory.mktemp("rec") / "run.mcap", ticks=100)


def _read_all(path):
    from aprebot.record.reader import open_recording

    rec = open_recording(path)
    ticks = rec.ticks()
    n = sum(1 for _ in rec.messages())
    return rec, ticks, n


def _garble(src: Path, dst: Path, at: float, n: int, seed: int = 0) -> Path:
    data = bytearray(src.read_bytes())
    k = int(len(data) * at)
    data[k:k + n] = np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes()
    dst.write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_a_damaged_chunk_is_skipped_by_the_index_and_counted(tmp_path, compression):
    good = write_recording(tmp_path / "good.mcap", ticks=100, compression=compression)
    _, all_ticks, n_all = _read_all(good)
    assert len(all_ticks) == 100
    bad = _garble(good, tmp_path / "bad.mcap", 0.5, 2000)
    rec, ticks, n = _read_all(bad)
    damage = rec.problems["corrupt_chunk"] + rec.problems["corrupt"]
    assert damage >= 1 and "truncated" not in rec.problems, dict(rec.problems)
    assert 80 <= len(ticks) < 100 and ticks[-1]["t"] == all_ticks[-1]["t"]  # read on to the end
    assert n_all * 0.8 <= n < n_all
    assert [t["t"] for t in ticks] == sorted(t["t"] for t in ticks)


def test_a_chunk_damaged_inside_reports_how_many_messages_it_held(synthetic, tmp_path):
    from aprebot.record.mcap_scan import read_summary

    with open(synthetic, "rb") as f:
        summary = read_summary(f, synthetic.stat().st_size)
    start = summary.starts[len(summary.starts) // 2]
    idx = summary.chunks[start]
    data = bytearray(synthetic.read_bytes())
    data[start + idx.chunk_length - 40:start + idx.chunk_length - 8] = b"\xff" * 32  # inside its compressed data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rec, ticks, _ = _read_all(bad)
    assert rec.problems["corrupt_chunk"] == 1 and rec.problems["corrupt_chunk_messages"] >= 1
    assert set(rec.problems) == {"corrupt_chunk", "corrupt_chunk_messages"}
    assert 95 <= len(ticks) < 100


def test_a_chunk_declaring_a_huge_size_is_damage_not_a_memory_error(synthetic, tmp_path):
    import struct

    from aprebot.record.mcap_scan import read_summary

    with open(synthetic, "rb") as f:
        summary = read_summary(f, synthetic.stat().st_size)
    start = summary.starts[3]
    data = bytearray(synthetic.read_bytes())
    struct.pack_into("<Q", data, start + 9 + 16, 1 << 62)  # the chunk's uncompressed size
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rec, ticks, _ = _bounded(lambda: _read_all(bad), seconds=10, megabytes=50)
    assert rec.problems["corrupt_chunk"] == 1 and len(ticks) >= 95


def test_without_a_summary_the_reader_stops_at_the_damage_and_says_so(synthetic, tmp_path):
    from aprebot.record.mcap_scan import read_summary

    with open(synthetic, "rb") as f:
        summary = read_summary(f, synthetic.stat().st_size)
    start = summary.starts[len(summary.starts) // 2]
    data = bytearray(synthetic.read_bytes())
    data[start:start + 2000] = np.random.default_rng(1).integers(0, 256, 2000, dtype=np.uint8).tobytes()
    data[-28:-8] = b"\0" * 20  # the footer's summary offsets and CRC: no summary
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    rec, ticks, _ = _read_all(bad)
    assert rec.problems["truncated"] == 1 and 30 < len(ticks) < 60, dict(rec.problems)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(synthetic.read_bytes()[: synthetic.stat().st_size * 2 // 3])
    rec, ticks, _ = _read_all(cut)
    assert dict(rec.problems) == {"truncated": 1} and 50 < len(ticks) < 80  # schemas, index: the end


@pytest.mark.integration
def test_replay_of_a_garbled_recording_goes_to_the_end_and_reports_the_damage(synthetic, tmp_path, capsys):
    bad = _garble(synthetic, tmp_path / "bad.mcap", 0.5, 2000)
    rc = main(["replay", str(bad), "--out", str(tmp_path / "out"), "--perception", "lidar", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0 and summary["damaged"] is True
    assert summary["problems"].get("corrupt_chunk", 0) + summary["problems"].get("corrupt", 0) >= 1
    assert 80 <= summary["ticks"] < 100  # not "stops at tick 51 of 100"


def test_bad_tick_records_are_counted_not_crashes(tmp_path):
    """Tick records with a NaN time, stamps that are not numbers or a decision that is not an
    object are skipped and counted; a control period that is not a number falls back to 20 ms."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from aprebot.record.reader import open_recording
    from aprebot.record.replay import control_period_of

    src = write_recording(tmp_path / "src.mcap", ticks=10)
    path = tmp_path / "odd.mcap"
    with open(src, "rb") as s, open(path, "wb") as f:
        reader = make_reader(s)
        w = Writer(f)
        w.start(profile="ros2", library="test")
        summary = reader.get_summary()
        ids = {sc.id: w.register_schema(sc.name, sc.encoding, sc.data) for sc in summary.schemas.values()}
        chan = {c.id: w.register_channel(c.topic, c.message_encoding, ids[c.schema_id])
                for c in summary.channels.values()}
        tick = next(c.id for c in summary.channels.values() if c.topic == "/aprebot/tick")
        bad = iter([b'{"t": NaN}', b'{"t": 1e300}', b'{"t": 0.5, "stamps": {"odom": "x"}}',
                    b'{"t": 0.5, "decision": 3}', b"[" * 100_000, b'{"t": 1' + b"0" * 5000 + b"}"])
        for _, channel, message in reader.iter_messages(log_time_order=False):
            data = next(bad, message.data) if channel.id == tick else message.data
            w.add_message(chan[channel.id], message.log_time, data, message.publish_time)
        w.finish()
    rec = open_recording(path)
    n = sum(1 for m in rec.messages() if m.role == "tick")
    assert rec.problems["undecodable"] == 6 and n == 4
    assert control_period_of({"control_period_s": "nan"}) == 0.02
    assert control_period_of({"control_period_s": "abc"}) == 0.02
    assert control_period_of({"control_period_s": "0.05"}) == 0.05


def test_replay_on_a_folder_that_is_not_a_bag_is_one_line(tmp_path, capsys):
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "notes.txt").write_text("hello")
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "metadata.yaml").write_text("::: [")
    for folder, words in ((plain, "not a rosbag2 recording (it has no metadata.yaml)"),
                          (fake, "not a readable rosbag2 recording")):
        rc = main(["replay", str(folder), "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and words in err and "\n" not in err and "internal error" not in err, err
        assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------- run --tree BAD


@pytest.mark.parametrize("command", [["run", "--scenario", "front_human", "--no-plot"],
                                     ["eval", "--suite", "quick", "--trials", "2", "--workers", "1"]])
def test_a_broken_tree_is_refused_before_any_folder_is_made(tmp_path, capsys, command):
    tree = tmp_path / "bad.yaml"
    tree.write_text("root:\n  type: nope\n")
    out = tmp_path / "runs" / "out"
    rc = main([*command, "--tree", str(tree), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "bad.yaml:2:9: unknown node type 'nope'" in err
    assert not (tmp_path / "runs").exists()


def test_a_run_that_fails_removes_only_the_empty_folders_it_made(tmp_path):
    from aprebot.cli.missions import _removed_if_empty_on_failure

    out = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError):
        with _removed_if_empty_on_failure(out):
            out.mkdir(parents=True)
            raise RuntimeError("the simulator failed")
    assert not (tmp_path / "a").exists()
    with pytest.raises(RuntimeError):
        with _removed_if_empty_on_failure(out):
            out.mkdir(parents=True)
            (out / "run.mcap").write_bytes(b"x")  # something was written: kept
            raise RuntimeError("late failure")
    assert (out / "run.mcap").is_file()


# -------------------------------------------------------------------------------- campaigns


def _row(index: int, **over) -> dict:
    row = {"index": index, "success": True, "collision": False, "fell": False, "recovered": True,
           "d_min_m": 1.0 + index, "clearance_m": 0.5, "tnl": 0.4, "late_trigger": False, "energy_j": 10.0,
           "t_trig_s": 1.0, "t_closest_s": 2.0, "t_recover_s": 3.0, "ttc_trig_s": 1.5, "direction": "front",
           "scenario": "front_human", "seed": index}
    row.update(over)
    return row


@pytest.fixture
def fake_campaign(tmp_path, monkeypatch, cfg):
    """run_campaign with trials that only return a row (recording which ran)."""
    import aprebot.eval.missions.campaign as ev

    ran: list[int] = []

    def fake(job):
        ran.append(job["index"])
        return _row(job["index"])

    monkeypatch.setattr(ev, "_run_one", fake)

    def run(trials: int = 4):
        stream = io.StringIO()
        summary = ev.run_campaign(suite="quick", trials=trials, base_seed=0, workers=1, perception="privileged",
                                  tree=str(TREE), config=cfg, out_dir=str(tmp_path / "eval"), stream=stream)
        return summary, stream.getvalue()

    return run, ran, tmp_path / "eval" / "results.jsonl"


def test_a_resumed_campaign_drops_bad_rows_by_line_and_runs_those_trials_again(fake_campaign):
    run, ran, results = fake_campaign
    run(4)
    assert ran == [0, 1, 2, 3]
    lines = results.read_text().splitlines()
    good = [json.loads(x) for x in lines]
    bad = [json.dumps(_row(0, d_min_m=99.0)),  # a second row for trial 0
           json.dumps(_row(1, success="yes")),
           json.dumps(_row(2, d_min_m=float("nan"))),  # json writes NaN
           json.dumps(_row(-1)), json.dumps(_row(99)), json.dumps({**_row(3), "index": "3"}),
           json.dumps([1, 2]), '{"index": 5, "succ']
    # trials 1 and 2 have only their bad row now; 0 and 3 keep their good one
    results.write_text("\n".join([lines[0], lines[3], *bad]) + "\n")
    ran.clear()
    summary, text = run(4)
    assert sorted(ran) == [1, 2]  # exactly the trials without a valid row
    for line_no, words in ((3, "a second row for trial 0 (its result is at line 1); ignored"),
                           (4, "trial 1: 'success' must be true or false, found \"yes\""),
                           (5, "trial 2: 'd_min_m' must be a finite number or null, found NaN"),
                           (6, "'index' must be an integer >= 0, found -1"),
                           (8, "'index' must be an integer >= 0, found \"3\""),
                           (9, "a row must be a JSON object, found [1, 2]"),
                           (10, "not a whole JSON object")):
        assert f"{results}:{line_no}: {words}" in text, (line_no, text)
    assert "1 row(s) for trials beyond --trials 4 (from 99)" in text
    assert summary["trials"] == 4 and summary["successes"] == 4
    d = summary["d_min_m"]
    assert d["n"] == 4 and math.isfinite(d["mean"]) and d["mean"] == pytest.approx(np.mean([1, 2, 3, 4]))
    assert good[0] == json.loads(results.read_text().splitlines()[0])  # nothing rewritten
    ran.clear()
    _, text = run(4)
    assert ran == [] and "resuming: 4 of 4" in text  # the re-run rows are used from now on


def test_an_error_row_is_replaced_by_its_retry(fake_campaign):
    run, ran, results = fake_campaign
    run(2)
    results.write_text(json.dumps({"index": 0, "error": "RuntimeError: boom"}) + "\n"
                       + results.read_text().splitlines()[1] + "\n")
    ran.clear()
    summary, text = run(2)
    assert ran == [0] and summary["trials"] == 2 and "unreadable" not in text


@pytest.mark.parametrize("content, words", [
    (b"", "not valid JSON"), (b"{\"suite\": \"quick\"", "not valid JSON"), (b"\xff\xfe\x00garbage", "not UTF-8"),
    (b"[1, 2]", "a JSON list, not an object"), (b"[" * 100_000, "not valid JSON")])
def test_a_corrupt_campaign_json_is_a_clear_refusal(tmp_path, capsys, content, words):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "campaign.json").write_bytes(content)
    rc = main(["eval", "--suite", "quick", "--trials", "1", "--workers", "1", "--out", str(out), "--json"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "campaign.json: unreadable (" in err and words in err and "it records which campaign" in err
    assert "internal error" not in err and "\n" not in err
    assert not (out / "results.jsonl").exists()
