"""Seeded mutation fuzzing of the file readers (issue 22): the YAML loader (configs, trees,
scenarios), the frame/track codec, the MCAP reader and the model loaders. Every mutated input
must end in the reader's documented error (or its documented fallback) within a bounded peak of
Python allocations (tracemalloc) — never another exception.

The default run tries a few hundred inputs per target in a few seconds; ``pytest -m slow
tests/test_fuzz.py -s`` runs the long seeded version and prints the number of inputs per target.
A crash leaves its input in the test's tmp folder (named in the failure); each one found so far
is kept below as a regression case.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

from recordings import write_recording

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "aprebot" / "models"
PEAK_MB = 64  # the most any single input may allocate (Python allocations, tracemalloc)

# ------------------------------------------------------------------------------ mutations

#: Fragments that reach the corners of YAML, JSON and binary readers.
TOKENS = [b"&a ", b"*a", b"<<: *a\n", b"!!python/object/apply:os.system ['true']", b"!!float ", b"!!int ",
          b"!!binary ", b"!!timestamp ", b"? ", b": ", b"- ", b"[", b"]", b"{", b"}", b"[" * 300, b"{a: " * 100,
          b"9" * 5000, b"1e999", b"-1e999", b".nan", b"NaN", b"Infinity", b"null", b"true", b"\t", b"\x00",
          b"\xff\xfe", b"\r\n", b"%YAML 1.1\n---\n", b"--- \n", b"...\n", b"'", b'"', b"\\", b"#", b"|\n  ",
          b">\n  ", b"@", b"`", b"\n" * 3, b"  " * 40, b'"' + b"x" * 1000 + b'"', b"1" * 400 + b".5",
          b"\xef\xbb\xbf", b"\x80\x81\x82"]


def mutate(data: bytes, rng: random.Random, rounds: int | None = None) -> bytes:
    """``data`` with 1–4 random mutations: bit flips, random bytes, a random range overwritten,
    deleted, duplicated or inserted, a cut, or a token of :data:`TOKENS` spliced in."""
    b = bytearray(data)
    for _ in range(rounds or rng.randint(1, 4)):
        op = rng.randrange(9)
        n = len(b)
        at = rng.randrange(n + 1) if n else 0
        if op == 0 and n:  # flip bits
            for _ in range(rng.randint(1, 8)):
                k = rng.randrange(n)
                b[k] ^= 1 << rng.randrange(8)
        elif op == 1 and n:  # random bytes here and there
            for _ in range(rng.randint(1, 16)):
                b[rng.randrange(n)] = rng.randrange(256)
        elif op == 2:  # overwrite a range with random bytes
            m = rng.choice((4, 64, 1024, 20_000))
            b[at:at + m] = rng.randbytes(min(m, max(1, n - at)))
        elif op == 3 and n:  # delete a range
            del b[at:at + rng.choice((1, 8, 256, 4096))]
        elif op == 4 and n:  # duplicate a range
            m = rng.choice((1, 16, 512))
            b[at:at] = b[at:at + m] * rng.choice((1, 2, 50))
        elif op == 5:  # insert random bytes
            b[at:at] = rng.randbytes(rng.choice((1, 8, 100)))
        elif op == 6 and n:  # cut
            del b[rng.randrange(n):]
        else:  # a token
            b[at:at] = rng.choice(TOKENS)
    return bytes(b)


def _crash(tmp_path: Path, target: str, i: int, data: bytes, exc: BaseException) -> str:
    path = tmp_path / f"crash-{target}-{i}.bin"
    path.write_bytes(data)
    return f"{target} input {i} raised {type(exc).__name__}: {str(exc)[:300]} (input kept in {path})"


class Budget:
    """Counts inputs and watches each one's peak of Python allocations."""

    def __init__(self, target: str):
        self.target, self.n, self.worst_mb, self.outcomes = target, 0, 0.0, {}
        self.crashes: list[str] = []

    def crash(self, text: str) -> None:
        """An input that raised what it must not: kept, and the run goes on (reported at the end)."""
        self.crashes.append(text)
        self.n += 1
        tracemalloc.reset_peak()

    def __enter__(self):
        tracemalloc.start()
        self._start = time.perf_counter()
        return self

    def one(self, outcome: str) -> None:
        peak = tracemalloc.get_traced_memory()[1] / 1e6
        tracemalloc.reset_peak()
        self.worst_mb = max(self.worst_mb, peak)
        assert peak < PEAK_MB, f"{self.target} input {self.n}: peak {peak:.0f} MB of Python allocations"
        self.n += 1
        self.outcomes[outcome] = self.outcomes.get(outcome, 0) + 1

    def __exit__(self, *exc):
        tracemalloc.stop()
        wall = time.perf_counter() - self._start
        print(f"\nfuzz {self.target}: {self.n} inputs in {wall:.1f} s, peak {self.worst_mb:.1f} MB; "
              f"outcomes {dict(sorted(self.outcomes.items()))}; crashes {len(self.crashes)}")
        if exc[0] is None:
            assert not self.crashes, f"{len(self.crashes)} crash(es):\n" + "\n".join(self.crashes[:20])
        return False


# ------------------------------------------------------------------------------ YAML


YAML_SEEDS = [REPO / "config" / "default.yaml", REPO / "config" / "aprebot_paper.yaml", REPO / "trees" / "aprebot.yaml",
              REPO / "trees" / "ablation_no_threat.yaml", REPO / "config" / "scenarios" / "crowd.yaml",
              REPO / "config" / "scenarios" / "lateral_human.yaml", REPO / "config" / "scenarios" / "suites.yaml"]


@contextlib.contextmanager
def _defaults_parsed_once():
    """The config loader parses the shipped defaults files once, not for every input (each input's
    own file is parsed in full): a pure-Python YAML parse of default.yaml is most of a load."""
    import aprebot.config.loader as loader

    real, cache = loader.load_yaml_file, {}
    shipped = {str((REPO / "config" / n).resolve()) for n in ("default.yaml", "sim.yaml")}

    def load(path):
        key = str(Path(path).resolve())
        if key not in shipped:
            return real(path)
        if key not in cache:
            cache[key] = real(path)
        return cache[key]

    loader.load_yaml_file = load
    try:
        yield
    finally:
        loader.load_yaml_file = real


def _yaml_one(path: Path, kind: str, cfg) -> str:
    """Load the file as ``kind``; the outcome's name (raises on anything undocumented)."""
    from aprebot.config import ConfigError, load_config
    from aprebot.config.yamlpos import YamlFileError, load_yaml_file
    from aprebot.decision.tree.loader import check_tree

    try:
        load_yaml_file(path)
    except YamlFileError:
        pass
    if kind == "config":
        try:
            load_config(files=[path])
            return "ok"
        except ConfigError:
            return "ConfigError"
    if kind == "base":  # as the defaults file: every key required
        try:
            load_config(base=path)
            return "ok"
        except ConfigError:
            return "ConfigError"
    if kind == "tree":
        return "problems" if check_tree(path, cfg) else "ok"
    from aprebot_sim.scenarios.catalog import ScenarioError, list_suites, load_scenario

    try:
        if kind == "suites":
            list_suites(path.parent)
        else:
            load_scenario(path)
        return "ok"
    except ScenarioError:
        return "ScenarioError"


def _kind(seed: Path) -> str:
    if seed.parent.name == "trees":
        return "tree"
    if seed.name == "suites.yaml":
        return "suites"
    if seed.parent.name == "scenarios":
        return "scenario"
    return "config"


def fuzz_yaml(tmp_path: Path, n: int, seed: int) -> Budget:
    from aprebot.config import load_config

    cfg = load_config()
    rng = random.Random(f"yaml-{seed}")
    seeds = [(p, _kind(p), p.read_bytes()) for p in YAML_SEEDS]
    scenes = tmp_path / "scenes"
    scenes.mkdir(exist_ok=True)
    for p in (REPO / "config" / "scenarios").glob("*.yaml"):
        (scenes / p.name).write_bytes(p.read_bytes())
    with _defaults_parsed_once(), Budget("yaml loader (configs, trees, scenarios, suites)") as budget:
        for i in range(n):
            path, kind, data = rng.choice(seeds)
            if kind == "config" and path.name == "default.yaml" and rng.random() < 0.3:
                kind = "base"
            data = mutate(data, rng)
            target = scenes / "suites.yaml" if kind == "suites" else tmp_path / f"f-{kind}.yaml"
            target.write_bytes(data)
            try:
                outcome = _yaml_one(target, kind, cfg)
            except Exception as exc:  # noqa: BLE001 — the point: report any other exception
                budget.crash(_crash(tmp_path, f"yaml-{kind}", i, data, exc))
                continue
            budget.one(f"{kind}:{outcome}")
    return budget


@pytest.mark.integration
def test_fuzz_yaml_short(tmp_path):
    budget = fuzz_yaml(tmp_path, 80, seed=0)
    assert budget.n == 80 and any(k.endswith(":ok") for k in budget.outcomes)  # not all refused


# ------------------------------------------------------------------------------ codec


def _tick_seeds() -> list[bytes]:
    ticks = REPO / "tests" / "data" / "ticks" / "behind_3m.jsonl"
    rows = [json.loads(line) for line in ticks.read_text().splitlines()]
    rich = {"t": 1.25, "robot": {"p": [0.1, -0.2, 0.3], "v": [0.5, 0.0, 0.0], "yaw": 0.7},
            "lidar_tracks": [{"id": 3, "p": [2.0, 0.5, 0.9], "v": [-1.0, 0.0, 0.0], "r": 0.3},
                             {"id": 9, "p": [5.0, -1.0, 0.2], "v": [0.0, 0.0, 0.0], "r": 0.1}],
            "camera_tracks": [{"id": 3, "p": [2.0, 0.5, 0.9], "v": [-1.0, 0.0, 0.0], "r": 0.3, "label": "human"}],
            "static_xy": [[1.0, 2.0], [1.2, 2.0]], "skill_active": True}
    return [json.dumps(r).encode() for r in rows[:3]] + [json.dumps(rich).encode()]


_LEAVES = [None, True, 0, -1, 2**63, 2**64, 10**400, 1e308, -0.0, float("nan"), float("inf"), "", "x", [], {},
           [1, 2], [1, 2, 3], [None, None, None], {"id": 1}]


def _mutate_obj(obj, rng: random.Random, depth: int = 0):
    """``obj`` (decoded JSON) with one value somewhere replaced by an odd one."""
    if isinstance(obj, dict) and obj and rng.random() < 0.8:
        k = rng.choice(list(obj))
        out = dict(obj)
        if rng.random() < 0.1:
            del out[k]
        else:
            out[k] = _mutate_obj(obj[k], rng, depth + 1)
        return out
    if isinstance(obj, list) and obj and rng.random() < 0.8:
        out = list(obj)
        k = rng.randrange(len(out))
        out[k] = _mutate_obj(out[k], rng, depth + 1)
        return out
    leaf = rng.choice(_LEAVES)
    return [leaf] * rng.choice((1, 3)) if rng.random() < 0.1 else leaf


def fuzz_codec(tmp_path: Path, n: int, seed: int) -> Budget:
    from aprebot.core.codec import ReplayProblem, TickLineError, parse_tick, read_ticks, tracks_from_json
    from aprebot.core.messages import Perception

    rng = random.Random(f"codec-{seed}")
    seeds = _tick_seeds()
    with Budget("frame/track codec (perception.jsonl)") as budget:
        for i in range(n):
            if rng.random() < 0.5:  # structure-aware: a decoded line with an odd value
                obj = _mutate_obj(json.loads(rng.choice(seeds)), rng)
                data = json.dumps(obj, allow_nan=True).encode()
            else:
                data = b"\n".join(mutate(rng.choice(seeds), rng) for _ in range(rng.randint(1, 3)))
            try:
                out = list(read_ticks(io.BytesIO(data)))
                for _, item in out:
                    assert isinstance(item, (Perception, ReplayProblem))
                try:
                    obj = json.loads(data.splitlines()[0]) if data.strip() else None
                except (ValueError, RecursionError, IndexError):
                    obj = None
                for fn in (parse_tick, lambda o: tracks_from_json(o.get("lidar_tracks") if isinstance(o, dict) else o)):
                    try:
                        fn(obj)
                    except TickLineError:
                        pass
                outcome = "problem" if any(isinstance(x, ReplayProblem) for _, x in out) else "ok"
            except Exception as exc:  # noqa: BLE001
                budget.crash(_crash(tmp_path, "codec", i, data, exc))
                continue
            budget.one(outcome)
    return budget


@pytest.mark.integration
def test_fuzz_codec_short(tmp_path):
    budget = fuzz_codec(tmp_path, 1500, seed=0)
    assert budget.outcomes.get("ok", 0) > 0 and budget.outcomes.get("problem", 0) > 0


# ------------------------------------------------------------------------------ MCAP


@pytest.fixture(scope="module")
def small_mcap(tmp_path_factory) -> bytes:
    """A 20-tick synthetic recording in 2 KB chunks (~20 KB) whose recorded config is a short
    overlay (the whole config is the YAML target's)."""
    meta = {"config_yaml": "threat:\n  alpha: 0.4\nmission:\n  stale_odometry_s: 0.5\n"}
    return write_recording(tmp_path_factory.mktemp("mcap") / "run.mcap", ticks=20, chunk_size=2048,
                           meta=meta).read_bytes()


def _mcap_one(path: Path, rig) -> str:
    from aprebot.config import ConfigError
    from aprebot.record.reader import RecordingError, open_recording
    from aprebot.record.replay import RecordingRobot, ReplayError, recorded_setup

    try:
        rec = open_recording(path)
    except RecordingError:
        return "RecordingError"
    rec.ticks()
    for _ in rec.messages():
        pass
    rec.rig_with(rig)
    try:
        recorded_setup(rec, path.parent / "setup")  # the recorded config, through the config loader
    except ConfigError:
        return "ConfigError"
    try:
        robot = RecordingRobot(rec, rig, control_period_s=0.02)
        for _ in range(min(robot.n_ticks, 30)):
            robot.odometry(), robot.lidar(), robot.skill_state()
            robot.wait_tick()
        robot.finish()
    except ReplayError:
        return "ReplayError"
    return "read:" + (",".join(sorted(rec.problems)) or "clean")


def fuzz_mcap(tmp_path: Path, data: bytes, n: int, seed: int) -> Budget:
    from aprebot.config import load_config
    from aprebot.core.frames import rig_from_config

    rig = rig_from_config(load_config())
    rng = random.Random(f"mcap-{seed}")
    path = tmp_path / "m.mcap"
    with _defaults_parsed_once(), Budget("MCAP reader (open, ticks, messages, rig, recorded setup, replay robot)") \
            as budget:
        for i in range(n):
            m = mutate(data, rng)
            path.write_bytes(m)
            try:
                outcome = _mcap_one(path, rig)
            except Exception as exc:  # noqa: BLE001
                budget.crash(_crash(tmp_path, "mcap", i, m, exc))
                continue
            budget.one(outcome.split(":")[0] if not outcome.startswith("read:") else
                       ("read clean" if outcome == "read:clean" else "read, problems counted"))
    return budget


@pytest.mark.integration
def test_fuzz_mcap_short(tmp_path, small_mcap):
    budget = fuzz_mcap(tmp_path, small_mcap, 40, seed=0)
    assert budget.outcomes.get("read, problems counted", 0) > 0


# ------------------------------------------------------------------------------ models


_MODEL_WORKER = r"""
import json, random, sys
sys.path.insert(0, sys.argv[1])
from pathlib import Path
from test_fuzz import mutate
from aprebot.decision.reflex.learned import ReflexModelError, _load as load_reflex
from aprebot.perception.predict.model import LstmPredictor, PredictorModelError
from aprebot.perception.camera.detector import YoloOnnxDetector, DetectorError
from aprebot.methods import MethodError
from aprebot.methods.omni import load_omni
LOADERS = {"reflex.onnx": (load_reflex, ReflexModelError), "predictor.onnx": (LstmPredictor, PredictorModelError),
           "omni.onnx": (lambda p: load_omni(str(p)), MethodError),
           "detector.onnx": (lambda p: YoloOnnxDetector(p, ("human:human",)), DetectorError)}
folder, models = Path(sys.argv[2]), Path(sys.argv[3])
crashes = []
for name, n, seed, card in json.loads(sys.argv[4]):
    load, error = LOADERS[name]
    rng = random.Random(f"model-{name}-{seed}-{card}")
    src = models / name
    data = src.read_bytes()
    path = folder / name
    out = {}
    for i in range(n):
        m = mutate(data, rng)
        path.write_bytes(m)
        (folder / "current.bin").write_bytes(m)  # what a native crash was reading
        if card:
            path.with_suffix(".json").write_bytes(src.with_suffix(".json").read_bytes())
        else:
            path.with_suffix(".json").unlink(missing_ok=True)
        try:
            load(path)
            key = "loaded"
        except error as exc:
            key = "hash mismatch" if "does not match" in str(exc) else "refused"
        except Exception as exc:
            (folder / f"crash-{name}-{int(card)}-{i}.bin").write_bytes(m)
            crashes.append(f"{name} input {i} (card {card}): {type(exc).__name__}: {str(exc)[:300]}")
            key = "CRASH"
        out[key] = out.get(key, 0) + 1
    print(json.dumps({"name": name, "card": card, "n": n, "outcomes": out}), flush=True)
if crashes:
    print(json.dumps({"crashes": crashes}))
    sys.exit(3)
"""


def fuzz_models(tmp_path: Path, plan: list[tuple[str, int, int, bool]]) -> list[dict]:
    """Mutated copies of shipped models (``plan``: name, inputs, seed, with its card) loaded by
    their loaders in one child process: onnxruntime is native code, and a crash there must fail
    this test, not end the test run."""
    folder = tmp_path / "models"
    folder.mkdir()
    proc = subprocess.run([sys.executable, "-c", _MODEL_WORKER, str(REPO / "tests"), str(folder), str(MODELS),
                           json.dumps(plan)], capture_output=True, text=True, timeout=3000, cwd=REPO,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, (f"the model loaders died with {proc.returncode}: {proc.stdout[-2000:]} "
                                  f"{proc.stderr[-2000:]}; the input is {folder / 'current.bin'}")
    results = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith('{"name"')]
    for r in results:
        print(f"\nfuzz model loader {r['name']} ({'with' if r['card'] else 'without'} its card): {r['n']} inputs; "
              f"outcomes {r['outcomes']}")
    assert len(results) == len(plan)
    return results


@pytest.mark.integration
def test_fuzz_model_loaders_short(tmp_path):
    names = ("reflex.onnx", "predictor.onnx", "omni.onnx", "detector.onnx")
    plan = [(name, 10, 0, True) for name in names] + [("reflex.onnx", 25, 0, False), ("predictor.onnx", 10, 0, False)]
    results = fuzz_models(tmp_path, plan)
    for r in results[:4]:  # with the card beside it, every damaged copy is caught before it is parsed
        assert r["outcomes"] == {"hash mismatch": 10}
    # without one (a user's own model), onnxruntime and the loaders' checks refuse it cleanly
    assert sum(results[4]["outcomes"].values()) == 25 and results[4]["outcomes"].get("refused", 0) > 0


def fuzz_cards_and_skills(tmp_path: Path, n: int, seed: int) -> Budget:
    """Mutated model cards beside an intact model, and mutated skill tables."""
    from aprebot.core.model_hash import check_model_hash, recorded_sha256
    from aprebot.robot.skill_tables import _checked_params, default_skill_params

    rng = random.Random(f"cards-{seed}")
    model = tmp_path / "reflex.onnx"
    model.write_bytes((MODELS / "reflex.onnx").read_bytes())
    cards = [(MODELS / f"{x}.json").read_bytes() for x in ("reflex", "detector", "omni", "predictor")]
    skills = (MODELS / "skills.json").read_bytes()
    with Budget("model cards and skill tables") as budget:
        for i in range(n):
            if rng.random() < 0.5:
                data = mutate(rng.choice(cards), rng)
                model.with_suffix(".json").write_bytes(data)
                try:
                    recorded_sha256(model)
                    check_model_hash(model, ValueError)
                    outcome = "card: checked or none"
                except ValueError:
                    outcome = "card: mismatch"
                except Exception as exc:  # noqa: BLE001
                    budget.crash(_crash(tmp_path, "card", i, data, exc))
                    continue
            else:
                data = mutate(skills, rng) if rng.random() < 0.5 else json.dumps(
                    _mutate_obj(json.loads(skills), rng), allow_nan=True).encode()
                try:  # what shipped_skill_params does with the file's text
                    _checked_params(json.loads(data)["params"], default_skill_params())
                    outcome = "skills: used"
                except (ValueError, KeyError, TypeError, RecursionError):
                    outcome = "skills: fallback"
                except Exception as exc:  # noqa: BLE001
                    budget.crash(_crash(tmp_path, "skills", i, data, exc))
                    continue
            budget.one(outcome)
    return budget


@pytest.mark.integration
def test_fuzz_cards_and_skill_tables_short(tmp_path):
    budget = fuzz_cards_and_skills(tmp_path, 400, seed=0)
    assert budget.outcomes.get("skills: fallback", 0) > 0


# ------------------------------------------------------------------------------ the long run


@pytest.mark.slow
def test_fuzz_long_seeded_run(tmp_path, small_mcap):
    """The long version (``pytest -m slow tests/test_fuzz.py -s``): a different seed and many more
    inputs per target; the counts are printed."""
    fuzz_yaml(tmp_path, 3000, seed=1)
    fuzz_codec(tmp_path, 30_000, seed=1)
    fuzz_mcap(tmp_path, small_mcap, 2000, seed=1)
    fuzz_cards_and_skills(tmp_path, 5000, seed=1)
    names = (("reflex.onnx", 500), ("predictor.onnx", 300), ("omni.onnx", 300), ("detector.onnx", 60))
    fuzz_models(tmp_path, [(name, n, 1, card) for name, n in names for card in (True, False)])


# ------------------------------------------------------------------------------ regressions

# Inputs the fuzzing found to crash a reader before it was fixed, kept as cases.

FUZZ_DATA = REPO / "tests" / "data" / "fuzz"


def test_regression_a_control_character_in_a_project_file_is_a_located_error(tmp_path):
    """yaml input 17 of seed 0 (lateral_human.yaml with a DEL byte): PyYAML's reader refused it
    before the loader's error handling began, so it surfaced as ``internal error: ReaderError``."""
    from aprebot.config import ConfigError, load_config
    from aprebot_sim.scenarios.catalog import ScenarioError, load_scenario

    bad = FUZZ_DATA / "scenario_control_character.yaml"
    with pytest.raises(ScenarioError, match=r"scenario_control_character\.yaml:1:28: YAML error: unacceptable "
                                            r"character #x007f \(special characters are not allowed\)"):
        load_scenario(bad)
    with pytest.raises(ConfigError, match=r"scenario_control_character\.yaml:1:28: .*#x007f"):
        load_config(files=[bad])
    with pytest.raises(ConfigError, match=r"--set threat\.alpha=\x04: .*unacceptable character #x0004"):
        load_config(sets=["threat.alpha=\x04"])


def test_regression_a_recorded_config_with_a_control_character_is_refused_in_one_line(tmp_path, capsys):
    """mcap input 2 of seed 0: the same reader error, reached through a recording's embedded config."""
    from aprebot.cli.main import main

    rec = write_recording(tmp_path / "run.mcap", ticks=10, meta={"config_yaml": "threat:\n  alpha: 0.4\x04\n"})
    assert main(["replay", str(rec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "recorded_config.yaml:2:13: YAML error: unacceptable character #x0004" in err
    assert "internal error" not in err


def test_regression_a_model_whose_metadata_is_not_utf8_is_refused(tmp_path, monkeypatch):
    """model input 16 of seed 0 (reflex.onnx without its card, one byte of its metadata flipped):
    onnxruntime loads it but raises UnicodeDecodeError reading the metadata, which escaped. The
    input is made here from the shipped model (a model file in the tree would need a card)."""
    from aprebot.decision.reflex import AnalyticSidestepReflex, LearnedReflex, learned

    data = bytearray((REPO / "aprebot" / "models" / "reflex.onnx").read_bytes())
    at = data.index(b'{"command"')  # inside the 'card' metadata string: same length, no longer UTF-8
    data[at + 2] = 0xFF
    bad = tmp_path / "reflex_metadata_not_utf8.onnx"
    bad.write_bytes(bytes(data))
    with pytest.raises(learned.ReflexModelError, match="unreadable model metadata"):
        learned._load(bad)
    monkeypatch.setattr(learned.LOG, "warning", lambda *a, **k: None)
    assert not LearnedReflex(bad, AnalyticSidestepReflex(1.0, 0.3)).loaded  # the documented fallback


@pytest.mark.parametrize("line, words", [
    # codec input 60 of seed 0 (and 14 more like it): an integer coordinate beyond float range
    ('{"t": 0.04, "robot": {"p": [0, 0, 0], "v": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": 7, "p": [-2.96, 1'
     + "0" * 400 + ', 0.5], "v": [1, 0, 0], "r": 0.3}], "camera_tracks": []}',
     "'lidar_tracks[0].p' holds a number too large"),
    ('{"t": 1' + "0" * 400 + ', "robot": {"p": [0, 0, 0], "yaw": 0}}', "'t' is too large for a float"),
    ('{"t": 0, "robot": {"p": [0, 0, 0], "yaw": 1' + "0" * 400 + '}}', "'robot.yaw' is too large"),
    ('{"t": 0, "robot": {"p": [0, 0, 0], "yaw": 0}, "lidar_tracks": [{"id": 1, "p": [0, 0, 0], "v": [0, 0, 0], '
     '"r": 1' + "0" * 400 + '}]}', "'lidar_tracks[0].r' is too large"),
    ('{"t": 0, "robot": {"p": [0, 0, 0], "yaw": 0}, "static_xy": [[1' + "0" * 400 + ', 0]]}', "'static_xy' holds"),
    ('{"t": ' + "7" * 5000 + ', "robot": {"p": [0, 0, 0], "yaw": 0}}', "not valid JSON: Exceeds the limit"),
    ("[" * 100_000, "not valid JSON: nested too deeply"),
])
def test_regression_odd_numbers_and_nesting_in_a_tick_line_are_problems_of_that_line(line, words):
    from aprebot.core.codec import ReplayProblem, read_ticks

    out = list(read_ticks(io.BytesIO(line.encode() + b"\n" + _tick_seeds()[0] + b"\n")))
    assert isinstance(out[0][1], ReplayProblem) and words in out[0][1].message, out[0][1]
    assert not isinstance(out[1][1], ReplayProblem)  # the next line is read as usual


def test_regression_an_overlong_tick_line_is_a_problem_not_a_memory_hog(monkeypatch):
    from aprebot.core import codec

    monkeypatch.setattr(codec, "MAX_LINE_BYTES", 1000)
    data = b'{"t": 0, "pad": "' + b"x" * 5000 + b'"}\n' + _tick_seeds()[0] + b"\n"
    out = list(codec.read_ticks(io.BytesIO(data)))
    assert [n for n, _ in out] == [1, 2] and "longer than" in out[0][1].message
    assert not isinstance(out[1][1], codec.ReplayProblem)
