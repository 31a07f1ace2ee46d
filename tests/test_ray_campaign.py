"""Campaigns on Ray (``aprebot eval --ray``): rows streamed into the resumable results file,
resume without resending, failed tasks left pending, and a real campaign on a local Ray giving
the rows of the local process pool."""

from __future__ import annotations

import io
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from aprebot.eval.missions.campaign import CampaignError, pending_trials, read_results, run_campaign, run_jobs  # noqa: E402
from aprebot.eval.missions.ray_jobs import RayCampaignError, run_on_ray  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TREE = REPO / "trees" / "aprebot.yaml"
# what a trial row holds that does not depend on where or how fast it ran
SAME_ROW_KEYS = ("index", "success", "collision", "fell", "d_min_m", "clearance_m", "tnl", "energy_j",
                 "scenario", "direction", "seed", "t_trig_s", "end", "ticks")

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")


# module level: Ray pickles them by name, and a worker imports this module
def _fake_trial(job: dict) -> dict:
    """A trial that records what the worker saw: its config, environment and paths."""
    from aprebot.eval.missions.campaign import worker_config

    cfg = worker_config()
    out = Path(job["out"])
    (out / f"ran-{job['index']}-{os.getpid()}").write_text("")
    return {"index": job["index"], "success": job["index"] % 2 == 0, "scenario": "fake", "direction": "front",
            "alpha": cfg.threat.alpha, "gamma": cfg.threat.gamma, "mujoco_gl": os.environ.get("MUJOCO_GL"),
            "out_absolute": out.is_absolute(), "pid": os.getpid()}


def _fake_trial_failing(job: dict) -> dict:
    """Trial 1 raises out of the task, trial 2 kills its worker process; the others run."""
    if job["index"] == 1:
        raise ValueError("trial one is broken")
    if job["index"] == 2:
        os._exit(3)
    return _fake_trial(job)


def _fake_trial_slow(job: dict) -> dict:
    """A trial that takes a minute (unless cancelled)."""
    time.sleep(60.0)
    return _fake_trial(job)


def _jobs(out: Path, indices) -> list[dict]:
    return [{"index": i, "out": str(out)} for i in indices]


def _ran(out: Path) -> list[int]:
    """The trial indices the fake trials ran, one per run (from their marker files)."""
    return sorted(int(p.name.split("-")[1]) for p in out.glob("ran-*"))


def _same(rows: dict) -> list[dict]:
    return [{k: rows[i].get(k) for k in SAME_ROW_KEYS} for i in sorted(rows)]


def test_a_missing_ray_says_what_to_install(monkeypatch, tmp_path, cfg):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(CampaignError, match=r"pip install 'aprebot\[ray\]'"):
        run_jobs(_jobs(tmp_path, [0]), 1, cfg, [], [], tmp_path / "results.jsonl", {}, 1, io.StringIO(),
                 run=_fake_trial, ray="local")
    with pytest.raises(RayCampaignError, match=r"pip install 'aprebot\[ray\]'"):
        run_on_ray("local", [], _fake_trial, [], [], lambda row: None, io.StringIO())


@pytest.mark.parametrize("address, says", [("127.0.0.1:1", "cannot reach a Ray cluster"),
                                            ("no-port-here", "expected HOST:PORT")])
def test_the_cli_refuses_a_ray_address_it_cannot_use_in_one_line(address, says, tmp_path, capsys):
    from aprebot.cli.main import main

    rc = main(["eval", "--suite", "quick", "--trials", "1", "--perception", "privileged", "--ray", address,
               "--out", str(tmp_path / "eval"), "--json"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    assert address in err and says in err and len(err.strip().splitlines()) == 1
    results = tmp_path / "eval" / "results.jsonl"
    assert not results.exists() or not results.read_text().strip()  # no trial ran


@pytest.mark.integration
def test_a_real_campaign_on_a_local_ray_gives_the_rows_of_local_processes(tmp_path, cfg):
    """`ray="local"` with 2 CPUs and the local single process run the same seeded trials to the
    same rows; the Ray it started is shut down after, and the workers wrote the trial folders."""
    was_running = ray.is_initialized()
    common = dict(suite="quick", trials=2, base_seed=0, perception="privileged", tree=str(TREE), config=cfg)
    on_ray = run_campaign(**common, workers=2, out_dir=str(tmp_path / "ray"), ray="local", stream=io.StringIO())
    local = run_campaign(**common, workers=1, out_dir=str(tmp_path / "local"), stream=io.StringIO())
    assert on_ray["errors"] == local["errors"] == 0 and on_ray["not_run"] == 0
    assert ray.is_initialized() == was_running
    ray_rows, _ = read_results(tmp_path / "ray" / "results.jsonl")
    local_rows, _ = read_results(tmp_path / "local" / "results.jsonl")
    assert sorted(ray_rows) == [0, 1]
    assert _same(ray_rows) == _same(local_rows)
    assert all((tmp_path / "ray" / "trials" / f"{i:04d}" / "metrics.json").exists() for i in (0, 1))


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray (2 CPUs) for the fake-trial tests: run_on_ray uses it as it is. Its workers
    import this module by name (pickled functions), so they get its folder on their path."""
    with pytest.MonkeyPatch.context() as mp:  # the workers inherit the environment of the Ray started here
        mp.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(Path(__file__).parent),
                                                             os.environ.get("PYTHONPATH")) if p))
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.ERROR,
                 object_store_memory=128 * 1024 ** 2)
    yield
    ray.shutdown()


@pytest.mark.integration
def test_rows_stream_into_the_results_file_with_the_workers_config(local_ray, tmp_path, monkeypatch, cfg):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MUJOCO_GL", raising=False)  # a worker started now does not inherit one
    Path("mine.yaml").write_text("threat:\n  gamma: 3.0\n")
    Path("out").mkdir()
    results = Path("out/results.jsonl")
    done, stream = {}, io.StringIO()
    run_jobs(_jobs(Path("out"), range(4)), 2, cfg, ["mine.yaml"], ["threat.alpha=0.25"], results, done, 4,
             stream, run=_fake_trial, ray="local")
    rows, bad = read_results(results)
    assert bad == 0 and sorted(rows) == [0, 1, 2, 3] and rows == done
    assert len(results.read_text().splitlines()) == 4
    for row in rows.values():  # the relative config file and out folder reached the workers
        assert (row["alpha"], row["gamma"], row["out_absolute"]) == (0.25, 3.0, True)
    assert _ran(Path("out")) == [0, 1, 2, 3]
    assert stream.getvalue().count("/4]") == 4  # one progress line per row, as it came back
    worker_gl = {row["mujoco_gl"] for row in rows.values()}
    assert worker_gl <= {"egl", os.environ.get("MUJOCO_GL")} and None not in worker_gl


@pytest.mark.integration
def test_a_failed_task_is_reported_not_recorded_and_resumed_alone(local_ray, tmp_path, cfg):
    """Trial 1 raises, trial 2's worker dies: both are reported, neither is in the file; the
    same campaign again sends only those two, and the file ends whole."""
    out = tmp_path / "out"
    out.mkdir()
    results = out / "results.jsonl"
    done, stream = {}, io.StringIO()
    run_jobs(_jobs(out, range(4)), 2, cfg, [], [], results, done, 4, stream, run=_fake_trial_failing, ray="local")
    text = stream.getvalue()
    assert sorted(read_results(results)[0]) == [0, 3]
    assert "trial 1: Ray task failed" in text and "ValueError: trial one is broken" in text
    assert "trial 2: Ray task failed" in text
    assert "2 trial(s) not recorded" in text
    done, todo = pending_trials(results, 4, io.StringIO())
    assert todo == [1, 2]
    run_jobs(_jobs(out, todo), 2, cfg, [], [], results, done, 4, io.StringIO(), run=_fake_trial, ray="local")
    rows, bad = read_results(results)
    assert bad == 0 and sorted(rows) == [0, 1, 2, 3]
    assert _ran(out) == [0, 1, 2, 3]  # 0 and 3 were not sent again
    order = [json.loads(line)["index"] for line in results.read_text().splitlines()]
    assert sorted(order[:2]) == [0, 3] and sorted(order[2:]) == [1, 2]  # appended, nothing rewritten


@pytest.mark.integration
def test_ctrl_c_cancels_the_outstanding_tasks(local_ray, tmp_path):
    """Ctrl-C (a SIGINT while the tasks run) cancels the outstanding tasks, says how many, and
    goes on up (the CLI exits 130); nothing is recorded."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, interrupt)
    stream, rows = io.StringIO(), []
    try:
        signal.setitimer(signal.ITIMER_REAL, 3.0)
        with pytest.raises(KeyboardInterrupt):
            run_on_ray("local", _jobs(tmp_path, range(3)), _fake_trial_slow, [], [], rows.append, stream, workers=2)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert rows == [] and "3 Ray task(s) cancelled" in stream.getvalue()
    deadline = time.monotonic() + 30.0  # the sleepers would hold both CPUs for a minute
    while ray.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
        time.sleep(0.2)
    assert ray.available_resources().get("CPU", 0) == 2
    assert _ran(tmp_path) == []
