"""``aprebot tree replay``: JSONL ticks in, one JSON decision per valid line out; bad lines named."""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from aprebot.cli.main import main

REPO = Path(__file__).resolve().parents[1]
TICKS = REPO / "tests" / "data" / "ticks"
TREE = REPO / "trees" / "aprebot.yaml"
TREES = sorted((REPO / "trees").glob("*.yaml"))
SCRIPT = Path(sys.executable).parent / "aprebot"
KEYS = {"t", "behaviour", "target_id", "threat_lidar", "threat", "beta", "yaw_rate", "v_cmd"}
BEHAVIOURS = {"scan", "reorient", "track", "retreat", "reflex"}




def _no_constants(name):
    raise AssertionError(f"replay output holds the non-JSON constant {name}")


def decisions_of(out: str) -> list[dict]:
    """Parse replay stdout strictly: one JSON object per line, no NaN/Infinity, exactly KEYS."""
    rows = []
    for line in out.splitlines():
        obj = json.loads(line, parse_constant=_no_constants)
        assert isinstance(obj, dict), line
        assert set(obj) == KEYS, line
        assert isinstance(obj["t"], float | int)
        assert obj["behaviour"] in BEHAVIOURS
        assert obj["target_id"] is None or isinstance(obj["target_id"], int)
        for k in ("threat_lidar", "threat", "beta", "yaw_rate"):
            assert isinstance(obj[k], float | int) and not isinstance(obj[k], bool), (k, line)
        assert isinstance(obj["v_cmd"], list) and len(obj["v_cmd"]) == 2
        assert all(isinstance(x, float | int) for x in obj["v_cmd"])
        rows.append(obj)
    return rows


def replay(capsys, ticks, *extra, tree=TREE) -> tuple[int, list[dict], str]:
    rc = main(["tree", "replay", "--tree", str(tree), "--ticks", str(ticks), *map(str, extra)])
    out, err = capsys.readouterr()
    return rc, decisions_of(out), err


def tick(t: float, tracks=(), camera=(), yaw: float = 0.0) -> dict:
    return {"t": t, "robot": {"p": [0.0, 0.0, 0.3], "v": [0.0, 0.0, 0.0], "yaw": yaw},
            "lidar_tracks": list(tracks), "camera_tracks": list(camera)}


def track(i: int, p, v, r: float = 0.3) -> dict:
    return {"id": i, "p": list(p), "v": list(v), "r": r}


def write_jsonl(path: Path, rows) -> Path:
    path.write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows), encoding="utf-8")
    return path


# ------------------------------------------------------------------------------ output format


@pytest.mark.parametrize("tree", TREES, ids=lambda p: p.name)
def test_one_decision_per_line_with_exactly_the_documented_keys(tmp_path, capsys, tree):
    rows = [tick(0.02 * k, [track(3, (2.5 - 0.02 * k, 0.3, 0.5), (-1, 0, 0))]) for k in range(5)]
    rows.insert(2, tick(0.03))  # no tracks at all
    f = write_jsonl(tmp_path / "in.jsonl", rows)
    rc, out, err = replay(capsys, f, tree=tree)
    assert rc == 0, err
    assert len(out) == len(rows)
    assert [d["t"] for d in out] == pytest.approx([r["t"] for r in rows])
    assert out[2]["target_id"] is None and out[2]["behaviour"] == "scan"
    assert all(d["target_id"] == 3 for i, d in enumerate(out) if i != 2)


def test_log_lines_go_to_stderr_not_stdout(tmp_path, capsys):
    f = write_jsonl(tmp_path / "in.jsonl", [tick(0.0, [track(1, (3, 0, 0.5), (-1, 0, 0))]), tick(0.1)])
    rc = main(["--log-level", "info", "tree", "replay", "--tree", str(TREE), "--ticks", str(f)])
    out, err = capsys.readouterr()
    assert rc == 0
    assert len(decisions_of(out)) == 2  # decisions_of fails on any non-JSON line
    assert "decision" in err


# ------------------------------------------------------------------------------ malformed input


def test_malformed_lines_are_reported_with_line_numbers_and_skipped(capsys):
    f = TICKS / "malformed.jsonl"
    rc, out, err = replay(capsys, f)
    assert rc == 2
    # valid lines 1, 6 and 10 still give their decisions, in order
    assert [d["t"] for d in out] == [0.0, 0.2, 0.4]
    assert all(d["target_id"] == 1 for d in out)
    problems = [ln for ln in err.splitlines() if re.match(rf"^{re.escape(str(f))}:\d+: ", ln)]
    by_line = {int(ln.split(":")[1]): ln for ln in problems}
    assert sorted(by_line) == [2, 3, 5, 7, 8, 9], err
    assert "not valid JSON" in by_line[2] and "column 50" in by_line[2]
    assert "missing 'robot'" in by_line[3]
    assert "'lidar_tracks[0]' is missing 'r'" in by_line[5]
    assert "'lidar_tracks[0].p' must be a list of 3 numbers" in by_line[7] and "[2.8, 0]" in by_line[7]
    assert "'t' goes backwards (0.1 after 0.2)" in by_line[8]
    assert "duplicate ids [1]" in by_line[9]
    assert f"{f}: 6 malformed line(s) skipped" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("bad, words", [
    ("[1, 2]", ["a tick must be a JSON object"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "extra": 1}', ["unknown field(s) ['extra']"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0]}}', ["'robot' must be an object with p, v, yaw"]),
    ('{"t": "soon", "robot": {"p": [0, 0, 0], "yaw": 0}}', ["'t' must be a number", '"soon"']),
    ('{"t": NaN, "robot": {"p": [0, 0, 0], "yaw": 0}}', ["'t' must be finite"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "v": null, "yaw": 0}}', ["'robot.v' must be a list of 3 numbers"]),
    ('{"t": 0.1, "robot": {"p": [0, null, 0], "yaw": 0}}', ["'robot.p' and 'robot.v' must not contain null"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": "a", "p": [1, 0, 0], "v": [0, 0, 0], "r": 0.3}]}',
     ["'lidar_tracks[0].id' must be an integer"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": true, "p": [1, 0, 0], "v": [0, 0, 0], "r": 0.3}]}',
     ["'lidar_tracks[0].id' must be an integer"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": 1, "p": [1, 0, 0], "v": [0, 0, 0], "r": -0.3}]}',
     ["'lidar_tracks[0].r' must be >= 0 m"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "camera_tracks": [{"id": 1, "p": [1, 0, 0], "v": [0, 0], "r": 0.3}]}',
     ["'camera_tracks[0].v' must be a list of 3 numbers"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": 1, "p": [1, 0, 0], "v": [0, 0, 0], "r": 0.3, "colour": "red"}]}',
     ["unknown field(s) ['colour']"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": {"id": 1}}',
     ["'lidar_tracks' must be a list of tracks"]),
    ('{"t": 0.1, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": 99999999999999999999, "p": [1, 0, 0], "v": [0, 0, 0], "r": 0.3}]}',
     ["'lidar_tracks[0].id' must fit in 64 bits"]),
], ids=lambda x: x if isinstance(x, str) and len(x) < 20 else None)
def test_each_kind_of_bad_line_is_named(tmp_path, capsys, bad, words):
    f = write_jsonl(tmp_path / "in.jsonl", [tick(0.0), bad, tick(0.2)])
    rc, out, err = replay(capsys, f)
    assert rc == 2
    assert [d["t"] for d in out] == [0.0, 0.2]
    line = next(ln for ln in err.splitlines() if ln.startswith(f"{f}:2: "))
    for w in words:
        assert w in line, line
    assert "Traceback" not in err and "internal error" not in err


def test_a_line_that_is_not_utf8_is_reported_not_a_crash(tmp_path, capsys):
    f = tmp_path / "in.jsonl"
    f.write_bytes(json.dumps(tick(0.0)).encode() + b"\n\xff\xfe{\"t\": 1}\n" + json.dumps(tick(0.2)).encode() + b"\n")
    rc, out, err = replay(capsys, f)
    assert rc == 2
    assert [d["t"] for d in out] == [0.0, 0.2]
    assert f"{f}:2: not valid UTF-8" in err
    assert "internal error" not in err


def test_blank_lines_are_ignored_but_counted(tmp_path, capsys):
    f = write_jsonl(tmp_path / "in.jsonl", ["", tick(0.0), "   ", "\t", tick(0.1), "{oops"])
    rc, out, err = replay(capsys, f)
    assert [d["t"] for d in out] == [0.0, 0.1]
    assert rc == 2
    assert f"{f}:6: not valid JSON" in err
    assert f"{f}: 1 malformed line(s) skipped" in err


def test_blank_lines_only_is_exit_0(tmp_path, capsys):
    f = write_jsonl(tmp_path / "in.jsonl", ["", "  ", tick(0.0), ""])
    rc, out, err = replay(capsys, f)
    assert rc == 0 and len(out) == 1
    assert "malformed" not in err


def test_crlf_line_endings(tmp_path, capsys):
    f = tmp_path / "in.jsonl"
    f.write_bytes((json.dumps(tick(0.0)) + "\r\n" + json.dumps(tick(0.1)) + "\r\n").encode())
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    assert [d["t"] for d in out] == [0.0, 0.1]


def test_equal_times_are_allowed_and_backwards_is_relative_to_the_last_good_line(tmp_path, capsys):
    f = write_jsonl(tmp_path / "in.jsonl", [tick(0.5), tick(0.5), '{"t": 9.0}', tick(0.4), tick(0.6)])
    rc, out, err = replay(capsys, f)
    assert rc == 2
    assert [d["t"] for d in out] == [0.5, 0.5, 0.6]
    assert f"{f}:3: missing 'robot'" in err
    assert f"{f}:4: 't' goes backwards (0.4 after 0.5)" in err


# ------------------------------------------------------------------------------ non-finite values


def test_nan_track_is_dropped_without_crashing(capsys):
    f = TICKS / "nan_track.jsonl"
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    assert len(out) == 3
    # line 1: the only track has a NaN x: dropped, nothing to engage
    assert out[0]["target_id"] is None and out[0]["behaviour"] == "scan"
    assert out[0]["threat_lidar"] == 0.0 and out[0]["yaw_rate"] == 0.0 and out[0]["v_cmd"] == [0.0, 0.0]
    # line 2: the same track, now valid, is engaged
    assert out[1]["target_id"] == 4 and out[1]["threat_lidar"] > 0
    # line 3: it turns NaN again; the other, valid track takes over
    assert out[2]["target_id"] == 9
    assert "tracks_dropped" in err and "Traceback" not in err


@pytest.mark.parametrize("field, value", [("p", "[null, 0, 0.5]"), ("p", "[Infinity, 0, 0.5]"),
                                          ("v", "[NaN, 0, 0]"), ("r", "NaN")])
def test_non_finite_track_fields_drop_that_track(tmp_path, capsys, field, value):
    good = {"id": 1, "p": [2.5, 0, 0.5], "v": [-1, 0, 0], "r": 0.3}
    bad = dict(good, id=2)
    text = json.dumps(tick(0.0, [bad]))
    text = text.replace(f'"{field}": {json.dumps(bad[field])}', f'"{field}": {value}', 1)
    assert value in text
    f = write_jsonl(tmp_path / "in.jsonl", [text, tick(0.02, [good])])
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    assert out[0]["target_id"] is None
    assert out[1]["target_id"] == 1


def test_non_finite_robot_state_holds_still(tmp_path, capsys):
    f = write_jsonl(tmp_path / "in.jsonl", [
        '{"t": 0.0, "robot": {"p": [0, 0, 0.3], "yaw": NaN}, "lidar_tracks": [{"id": 1, "p": [2, 0, 0.5], "v": [-1, 0, 0], "r": 0.3}]}',
        '{"t": 0.1, "robot": {"p": [Infinity, 0, 0.3], "yaw": 0}, "lidar_tracks": [{"id": 1, "p": [2, 0, 0.5], "v": [-1, 0, 0], "r": 0.3}]}',
        tick(0.2, [track(1, (2, 0, 0.5), (-1, 0, 0))]),
    ])
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    for d in out[:2]:
        assert d["behaviour"] == "scan" and d["target_id"] is None
        assert d["yaw_rate"] == 0.0 and d["v_cmd"] == [0.0, 0.0]
    assert out[2]["target_id"] == 1


# ------------------------------------------------------------------------------ empty input, stdin


def test_empty_file_gives_no_output_and_exit_0(capsys):
    rc, out, err = replay(capsys, TICKS / "empty.jsonl")
    assert rc == 0
    assert out == []
    assert "malformed" not in err


def test_ticks_dash_reads_stdin(monkeypatch, capsys):
    lines = [tick(0.0, [track(2, (2, 1, 0.5), (-1, -0.5, 0))]), "{bad", tick(0.1)]
    data = "".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in lines)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data.encode()), encoding="utf-8"))
    rc, out, err = replay(capsys, "-")
    assert rc == 2
    assert [d["t"] for d in out] == [0.0, 0.1]
    assert out[0]["target_id"] == 2
    assert "<stdin>:2: not valid JSON" in err
    assert "<stdin>: 1 malformed line(s) skipped" in err


def test_ticks_dash_reads_a_text_only_stdin(monkeypatch, capsys):
    """A replaced sys.stdin without a binary buffer (io.StringIO) works too."""
    monkeypatch.setattr(sys, "stdin", io.StringIO(json.dumps(tick(0.0)) + "\n"))
    rc, out, _ = replay(capsys, "-")
    assert rc == 0 and len(out) == 1


@pytest.mark.integration
def test_console_script_replays_stdin(tmp_path):
    assert SCRIPT.is_file(), f"{SCRIPT} missing: run `pip install -e . --no-deps` in the checkout"
    data = (TICKS / "behind_3m.jsonl").read_text(encoding="utf-8") + "[]\n"
    res = subprocess.run([str(SCRIPT), "tree", "replay", "--tree", str(TREE), "--ticks", "-"],
                         cwd=tmp_path, input=data, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    out = decisions_of(res.stdout)
    assert len(out) == 10
    assert "<stdin>:11: a tick must be a JSON object" in res.stderr
    assert "Traceback" not in res.stderr


# ------------------------------------------------------------------------------ decision branches


def _behind(tmp_path: Path, dist: float, speed: float) -> Path:
    """Robot at the origin facing +x; one track ``dist`` m straight behind it closing at ``speed``."""
    rows = []
    for k in range(10):
        t = round(0.02 * k, 6)
        rows.append({"t": t, "robot": {"p": [0.0, 0.0, 0.0], "v": [0.0, 0.0, 0.0], "yaw": 0.0},
                     "lidar_tracks": [track(7, (-dist + speed * t, 0.0, 0.5), (speed, 0.0, 0.0))],
                     "camera_tracks": []})
    return write_jsonl(tmp_path / f"behind_{dist}_{speed}.jsonl", rows)


def test_track_behind_3m_reorients_within_the_yaw_limit(capsys, cfg):
    """[-3, 0, 0.5] closing at 1 m/s, no camera track: the robot turns toward it ('reorient',
    which outranks the retreat that runs meanwhile on the LiDAR estimate), at most at the limit."""
    limit = cfg.get("reorient.max_yaw_rate_rad_s")
    assert limit == 2.0
    f = TICKS / "behind_3m.jsonl"
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    assert len(out) == 10
    assert [d["behaviour"] for d in out] == ["reorient"] * 10
    for d in out:
        assert d["target_id"] == 7
        assert 0.0 < abs(d["yaw_rate"]) <= limit
        # T = 0.21 > retreat.threat_on: it also steps out of the walker's path (retreat.direction escape)
        assert abs(d["v_cmd"][0]) < 1e-9 and abs(d["v_cmd"][1]) > 0.0
    rc, out, err = replay(capsys, f, "--set", "retreat.direction=radial")
    assert rc == 0, err
    for d in out:  # the paper's radial retreat walks forward, away from the walker
        assert d["v_cmd"][0] > 0.0 and abs(d["v_cmd"][1]) < 1e-9
    rc, out, err = replay(capsys, f, "--set", "reorient.max_yaw_rate_rad_s=0.5")
    assert rc == 0, err
    assert [d["behaviour"] for d in out] == ["reorient"] * 10
    assert all(0.0 < abs(d["yaw_rate"]) <= 0.5 for d in out)
    assert max(abs(d["yaw_rate"]) for d in out) == pytest.approx(0.5)  # the limit binds


def test_track_behind_5m_reorients_with_the_default_config(tmp_path, capsys):
    f = _behind(tmp_path, 5.0, 1.0)  # T = 0.12 < retreat.threat_on: turning only
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    assert [d["behaviour"] for d in out] == ["reorient"] * 10
    assert all(d["v_cmd"] == [0.0, 0.0] for d in out)
    assert all(0.0 < abs(d["yaw_rate"]) <= 2.0 for d in out)
    rc, out, _ = replay(capsys, f, "--set", "reorient.max_yaw_rate_rad_s=0.5")
    assert [d["behaviour"] for d in out] == ["reorient"] * 10
    assert all(0.0 < abs(d["yaw_rate"]) <= 0.5 for d in out)
    assert max(abs(d["yaw_rate"]) for d in out) == pytest.approx(0.5)


def test_no_reorient_ablation_never_reorients(tmp_path, capsys):
    f = _behind(tmp_path, 5.0, 1.0)
    rc, out, err = replay(capsys, f, tree=REPO / "trees" / "ablation_no_reorient.yaml")
    assert rc == 0, err
    assert all(d["behaviour"] != "reorient" for d in out)
    assert all(d["yaw_rate"] == 0.0 for d in out)
    assert all(d["target_id"] == 7 for d in out)


def test_camera_on_target_tracks_instead_of_reorienting(tmp_path, capsys):
    """A walker ahead, in the camera: 'track' (keep it centred), not 'reorient'."""
    rows = []
    for k in range(5):
        t = round(0.02 * k, 6)
        tr = track(3, (5.0 - 0.5 * t, 0.5, 0.9), (-0.5, 0.0, 0.0))
        rows.append(tick(t, [tr], [tr]))
    f = write_jsonl(tmp_path / "in.jsonl", rows)
    rc, out, err = replay(capsys, f)
    assert rc == 0, err
    assert [d["behaviour"] for d in out] == ["track"] * 5
    assert all(d["target_id"] == 3 and math.isfinite(d["yaw_rate"]) for d in out)
    assert all(d["yaw_rate"] > 0 for d in out)  # the walker is left of the heading: turn left


def test_a_recorded_ablation_keeps_the_tree_it_extends(tmp_path):
    """An ablation tree extends the shipped one: the recording keeps both files' text, and a
    replay whose files changed since rebuilds the recorded tree from them, not from today's base."""
    import shutil
    from types import SimpleNamespace

    from aprebot.config import load_config
    from aprebot.decision.tree.loader import check_tree
    from aprebot.record.replay import recorded_setup
    from aprebot.record.writer import run_meta

    repo = Path(__file__).resolve().parents[1]
    here = tmp_path / "trees"
    here.mkdir()
    for name in ("aprebot.yaml", "ablation_no_reorient.yaml"):
        shutil.copy(repo / "trees" / name, here / name)
    cfg = load_config()
    meta = run_meta(cfg, str(here / "ablation_no_reorient.yaml"), "aprebot", "lidar", 0.02)
    assert set(json.loads(meta["tree_extends_yaml"])) == {"aprebot.yaml"}
    rec = SimpleNamespace(meta=meta)
    _, same = recorded_setup(rec, tmp_path / "r1")
    assert same == str(here / "ablation_no_reorient.yaml")  # unchanged files: replayed in place
    (here / "aprebot.yaml").write_text("root: {type: NotANode}\n")  # today's base is another tree
    _, tree = recorded_setup(rec, tmp_path / "r2")
    assert Path(tree).is_relative_to(tmp_path / "r2")
    assert check_tree(tree, cfg) == []  # the recorded base, not today's broken one


def test_a_recorded_tree_extending_an_absolute_path_is_refused_by_name(tmp_path):
    from types import SimpleNamespace

    from aprebot.record.reader import RecordingError
    from aprebot.record.replay import recorded_setup

    rec = SimpleNamespace(meta={"tree_yaml": "extends: /etc/x.yaml\n", "tree_path": str(tmp_path / "gone.yaml"),
                                "tree_extends_yaml": json.dumps({"/etc/x.yaml": "root: {}\n"})})
    with pytest.raises(RecordingError, match="absolute path"):
        recorded_setup(rec, tmp_path / "r")
