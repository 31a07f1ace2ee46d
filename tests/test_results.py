"""The results file (``--results FILE``, ``make results``): the writer (a section added, replaced
in place, the others kept, the stamps, broken markers refused with FILE:LINE, the atomic write)
and each measuring command's ``--results`` on its smallest run (fake trials where the tests have
them)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import aprebot.eval.missions.campaign as campaign
import aprebot.eval.perception.tracks as tracks
import aprebot.methods as methods
from aprebot.eval import results
from aprebot.eval.results import HEADER, SIGNATURE, ResultsFileError, check_file, git_commit, write_section

REPO = Path(__file__).resolve().parents[1]
SCRIPT = Path(sys.executable).parent / "aprebot"


def sections(text: str) -> list[str]:
    """The keys of a results file's sections, in order."""
    return re.findall(r"^<!-- results:(.+) -->$", text, flags=re.M)


def body_of(text: str, key: str) -> str:
    start = text.index(f"<!-- results:{key} -->")
    return text[start:text.index(f"<!-- /results:{key} -->", start)]


# ------------------------------------------------------------------------------- the writer


def test_a_section_is_added_with_its_stamps(tmp_path):
    path = tmp_path / "docs" / "results.md"
    write_section(path, "bench tick", "bench tick", "| a | b |\n|---|---|\n| 1 | 2 |", ["bench", "tick", "--ticks", "5"])
    text = path.read_text()
    assert text.startswith(HEADER) and "make results" in HEADER and "generated" in HEADER
    assert sections(text) == ["bench tick"]
    sec = body_of(text, "bench tick")
    assert "## bench tick" in sec and "| 1 | 2 |" in sec
    assert "- command: `aprebot bench tick --ticks 5`" in sec
    assert re.search(r"- commit: ([0-9a-f]{4,}(\+dirty)?|unknown)\n", sec)
    assert re.search(r"- date: \d{4}-\d\d-\d\d \d\d:\d\d UTC\n", sec)
    assert re.search(r"- machine: .+, \d+ CPUs; .*Python \d+\.\d+", sec)
    assert text.endswith("<!-- /results:bench tick -->\n")


def test_a_rerun_replaces_its_section_in_place_and_keeps_the_others(tmp_path):
    path = tmp_path / "results.md"
    for key in ("eval a", "eval b", "eval c"):
        write_section(path, key, key, f"old {key}", ["eval"])
    write_section(path, "eval b", "eval b", "new b\nsecond line", ["eval", "--again"])
    text = path.read_text()
    assert sections(text) == ["eval a", "eval b", "eval c"]
    assert "old eval b" not in text and "new b\nsecond line" in body_of(text, "eval b")
    assert "old eval a" in body_of(text, "eval a") and "old eval c" in body_of(text, "eval c")
    assert "`aprebot eval --again`" in body_of(text, "eval b")
    write_section(path, "eval d", "eval d", "d", ["eval"])
    assert sections(path.read_text()) == ["eval a", "eval b", "eval c", "eval d"]
    assert path.read_text().count(SIGNATURE) == 1


@pytest.mark.parametrize("lines, line, words", [
    (["<!-- results:x -->", "a"], 3, "never closed"),
    (["<!-- /results:x -->"], 3, "never opened"),
    (["<!-- results:x -->", "<!-- results:y -->", "<!-- /results:y -->"], 4, "opens inside"),
    (["<!-- results:x -->", "<!-- /results:y -->"], 4, "closed by"),
    (["<!-- results:x -->", "<!-- /results:x -->", "<!-- results:x -->", "<!-- /results:x -->"], 5, "twice"),
    (["<!-- results: x", "text"], 3, "malformed"),
])
def test_broken_markers_are_refused_naming_file_and_line(tmp_path, lines, line, words):
    path = tmp_path / "results.md"
    text = "\n".join([SIGNATURE, "# Results", *lines]) + "\n"
    path.write_text(text)
    with pytest.raises(ResultsFileError, match=rf"^{re.escape(str(path))}:{line}: .*{words}"):
        check_file(path)
    with pytest.raises(ResultsFileError):
        write_section(path, "z", "z", "body", [])
    assert path.read_text() == text  # nothing written


def test_a_file_that_is_not_a_results_file_is_never_overwritten(tmp_path):
    path = tmp_path / "README.md"
    path.write_text("# my notes\n")
    with pytest.raises(ResultsFileError, match=rf"{re.escape(str(path))}:1: not a results file"):
        write_section(path, "z", "z", "body", [])
    assert path.read_text() == "# my notes\n"


def test_an_interrupted_write_loses_nothing(tmp_path, monkeypatch):
    path = tmp_path / "results.md"
    write_section(path, "a", "a", "kept", [])
    before = path.read_text()

    def crash(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(results.os, "replace", crash)
    with pytest.raises(KeyboardInterrupt):
        write_section(path, "b", "b", "lost", [])
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["results.md"]  # no temporary file left


def test_the_commit_stamp(tmp_path):
    assert git_commit(tmp_path) == "unknown"  # not a checkout
    repo = tmp_path / "repo"
    repo.mkdir()
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}
    for cmd in (["init", "-q"], ["add", "."], ["commit", "-q", "-m", "x"]):
        if cmd[0] == "add":
            (repo / "a.py").write_text("x = 1\n")
            (repo / "results.md").write_text("r\n")
        subprocess.run(["git", "-C", str(repo), *cmd], check=True, env=env, capture_output=True)
    clean = git_commit(repo, exclude=repo / "results.md")
    assert re.fullmatch(r"[0-9a-f]{4,}", clean)
    (repo / "results.md").write_text("changed\n")
    assert git_commit(repo, exclude=repo / "results.md") == clean  # the results file itself does not count
    (repo / "a.py").write_text("x = 2\n")
    assert git_commit(repo, exclude=repo / "results.md") == clean + "+dirty"


# ----------------------------------------------------------------------------- the commands


@pytest.mark.integration
def test_bench_tick_results_console_script(tmp_path):
    """As a user runs it (a subprocess: the bench pins its process to one core); a broken results
    file is refused before anything is measured."""
    path = tmp_path / "results.md"
    argv = ["bench", "tick", "--ticks", "5", "--tracks", "2", "--results", str(path)]
    proc = subprocess.run([str(SCRIPT), *argv], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "tree/floor" in proc.stdout and "--results: section 'bench tick tracks=2 ticks=5'" in proc.stderr
    sec = body_of(path.read_text(), "bench tick tracks=2 ticks=5")
    assert f"`aprebot {' '.join(argv)}`" in sec
    assert "| tree tick |" in sec and "tree/floor" in sec and "Behaviours:" in sec

    path.write_text(path.read_text().replace("<!-- /results:", "<!-- /results: broken"))
    proc = subprocess.run([str(SCRIPT), *argv], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert re.fullmatch(rf"--results {re.escape(str(path))}:\d+: .*\n", proc.stderr), proc.stderr


def fake_eval_trial(job: dict) -> dict:
    """Trial i from direction i % 4, won when i % 4 < 3."""
    i = job["index"]
    ok = i % 4 < 3
    return {"index": i, "success": ok, "collision": not ok, "fell": False, "recovered": True,
            "d_min_m": 0.3 + 0.01 * i, "clearance_m": 0.1, "tnl": 0.2, "late_trigger": False, "energy_j": 900.0,
            "direction": ("front", "left", "right", "rear")[i % 4], "scenario": f"fake_{i % 2}",
            "seed": job["base_seed"] + i, "method": job["method"], "perception": job["perception"]}


def test_eval_results_replaced_on_rerun(run_cli, tmp_path, monkeypatch):
    monkeypatch.setattr(campaign, "_run_one", fake_eval_trial)
    path = tmp_path / "results.md"
    argv = ["eval", "--suite", "quick", "--trials", 4, "--seed", 7, "--perception", "privileged", "--workers", 1,
            "--out", tmp_path / "ev", "--results", path]
    monkeypatch.setattr(sys, "argv", ["aprebot", *map(str, argv)])
    rc, printed, err = run_cli(*argv)
    assert rc == 0, err
    assert "ASR" in printed and "--results" not in printed and f"--results: section 'eval quick" in err
    key = "eval quick privileged s7 x4"
    sec = body_of(path.read_text(), key)
    assert "| ASR | 75.0 % | [30.1, 95.4] % |" in sec
    assert "| d_min | 0.310 ± 0.008 m (n=3) |" in sec and "| E | 900.0 ± 0.0 J (n=3) |" in sec
    assert "| rear | 0.0 % |" in sec and "| fake_0 | 100.0 % |" in sec
    assert "--results" in sec and "quick x4, perception privileged" in sec
    rc, _, _ = run_cli(*argv, "--json")
    assert rc == 0 and sections(path.read_text()) == [key]


def fake_perception_trial(job: dict) -> dict:
    """A walker seen perfectly for 2 s (frames.jsonl's row of one trial)."""
    frames = []
    for k in range(20):
        t = round(0.1 * k, 4)
        row = [{"id": 1, "p": [2.0 + t, 0.0, 0.9], "v": [1.0, 0.0, 0.0], "r": 0.3}]
        frames.append({"t": t, "k": 5 * k, "robot": [0.0, 0.0, 0.3], "gt": row,
                       "hyp": [{**row[0], "id": 101}]})
    return {"index": job["index"], "scenario": "fake", "seed": job["index"], "clutter": False,
            "frame_period_s": 0.1, "kinds": {"1": "human"}, "moving_since": {"1": 0.0}, "frames": frames}


def test_eval_perception_results(run_cli, tmp_path, monkeypatch):
    monkeypatch.setattr(tracks, "_run_one", fake_perception_trial)
    path = tmp_path / "results.md"
    rc, printed, err = run_cli("eval-perception", "--suite", "quick", "--trials", 1, "--workers", 1, "--match-m", 0.4,
                               "--out", tmp_path / "ep", "--results", path)
    assert rc == 0, err
    assert "MOTA 1.000" in printed
    sec = body_of(path.read_text(), "eval-perception quick lidar+camera s0 x1 match=0.4")
    assert "| MOTA | 1.000 |" in sec and "| IDF1 | 1.000 |" in sec and "| human | 1 | 20 |" in sec


def fake_paper_trial(job: dict) -> dict:
    """:func:`fake_eval_trial`, with the dodgeability oracle's entry when the campaign runs it
    (the paper's aprebot campaign does): even trials dodgeable."""
    row = fake_eval_trial(job)
    if job.get("feasibility") is not None:
        i, dodge = job["index"], job["index"] % 2 == 0
        row["feasibility"] = {"primitives": "ref-v2", "applicable": True, "delays": {
            f"{float(d):g}": {"dodgeable": dodge, "by": [], "best_clearance_m": None,
                              "outcome": "won" if row["success"] else ("execution" if dodge else "not_dodgeable")}
            for d in job["feasibility"]}}
    return row


@pytest.fixture
def fake_paper(monkeypatch):
    """Trials by :func:`fake_paper_trial`, and a method registry of aprebot only."""
    methods.available_methods()
    monkeypatch.setattr(methods, "METHODS", {"aprebot": methods.METHODS["aprebot"]})
    monkeypatch.setattr(methods, "_loaded", True)
    monkeypatch.setattr(campaign, "_run_one", fake_paper_trial)


@pytest.mark.integration
def test_paper_results(run_cli, tmp_path, fake_paper):
    path = tmp_path / "results.md"
    rc, printed, err = run_cli("paper", "--trials", 4, "--workers", 1, "--only", "aprebot", "--out", tmp_path / "p",
                               "--json", "--results", path)
    assert rc == 0, err  # the other rows are not asked for
    sec = body_of(path.read_text(), "paper paper s1000 x4 only=aprebot")
    assert "### Table I" in sec and "### Table II" in sec and "| Row | ASR (95 % CI) | won / dodgeable |" in sec
    assert "75 % [30, 95]" in sec and "ordering on ASR" in sec and "### Paired comparisons" in sec
    assert "| 2/2 (100 %) |" in sec and "### Wall time" in sec and "Figures in " in sec and "`fig_tnl.png`" in sec
    assert "### Sensor faults" not in sec and "### Dynamics" not in sec  # not asked for
    assert "headline" not in err  # no README with the markers beside tmp_path


@pytest.mark.integration
def test_paper_results_redraw_the_readme_headline(run_cli, tmp_path, fake_paper):
    """``--results DOCS/results.md`` rewrites the headline of the README above it (when it has the
    markers) from the section just written; the rest of the README stays."""
    readme = tmp_path / "README.md"
    readme.write_text(f"# X\n\nabove\n\n{results.HEADLINE_OPEN}\nstale\n{results.HEADLINE_CLOSE}\n\nbelow\n")
    path = tmp_path / "docs" / "results.md"
    rc, _, err = run_cli("paper", "--trials", 4, "--workers", 1, "--only", "aprebot", "--only", "no_threat",
                         "--out", tmp_path / "p", "--results", path)
    assert rc == 0, err
    text = readme.read_text()
    assert "stale" not in text and text.startswith("# X\n\nabove\n\n") and text.endswith("\n\nbelow\n")
    block = results.readme_headline(text)
    assert block == results.headline_markdown(path.read_text(), "docs/results.md")
    assert "| APREBot (ours) | 75 % [30, 95] | 78.7 % | — |" in block and "[docs/results.md](docs/results.md)" in block
    assert "| Raycast | not run | 34.8 % | not run |" in block  # not selected: no figures
    assert "no_threat not separated (net +0, p 1.000)" in block  # the fake scores every aprebot variant alike
    assert f"headline of {readme}" in err


_PAPER_SECTION = """<!-- results:paper paper s1000 x100 faults x36 dynamics x36 -->
## paper: paper x100 (seed 1000), faults x36, dynamics x36

- command: `aprebot paper --results docs/results.md`
- commit: abc1234
- date: 2026-12-25 10:00 UTC
- machine: test

### Table I: methods

| Row | ASR (95 % CI) | won / dodgeable | stops | d_min [m] | TNL | E [J] | trials | notes |
|---|---|---|---|---|---|---|---|---|
| Raycast (`raycast`) | 40 % [31, 50] (paper 34.8 ± 10.2) | — | — | — | — | — | 100 | |
| Omni (`omni`) | not run: MethodError: a \\| pipe | — | — | — | — | — | — | |
| APREBot (ours) (`aprebot`) | 80 % [71, 87] (paper 78.7 ± 8.1) | — | — | — | — | — | 100 | |

### Paired comparisons (McNemar's exact test)

| Comparison | pairs | both won | only first | only second | net | p | verdict |
|---|---|---|---|---|---|---|---|
| APREBot (ours) (`aprebot`) vs Raycast (`raycast`) | 100 | 38 | 42 | 2 | +40 | 1.2e-10 | better, p < 0.05 |
| APREBot (ours) (`aprebot`) vs Omni (`omni`) | — | — | — | — | — | — | not run: no figures for omni |
| APREBot (full) (`full`) vs w/o Threat (`no_threat`) | 100 | 70 | 10 | 2 | +8 | 0.039 | better, p < 0.05 |

<!-- /results:paper paper s1000 x100 faults x36 dynamics x36 -->
"""


def test_headline_is_drawn_from_the_complete_latest_paper_section():
    partial = _PAPER_SECTION.replace("x100 faults x36 dynamics x36 -->", "x100 only=raycast -->").replace(
        "2026-12-25", "2026-12-26").replace("| 40 % [31, 50]", "| 10 % [5, 18]")
    text = SIGNATURE + "\n\n" + _PAPER_SECTION + "\n" + partial
    key, _ = results.paper_section(text)
    assert key == "paper paper s1000 x100 faults x36 dynamics x36"  # complete before partial, even if older
    block = results.headline_markdown(text, "results.md")
    assert "commit abc1234, 2026-12-25 10:00 UTC" in block and "section `paper paper s1000 x100 faults x36" in block
    assert "| Raycast | 40 % [31, 50] | 34.8 % | better, p < 0.05 (net +40, p 1.2e-10) |" in block
    assert "| Omni | not run | — | not run |" in block and "| APREBot (ours) | 80 % [71, 87] | 78.7 % | — |" in block
    assert "no_threat better, p < 0.05 (net +8, p 0.039)" in block and "no_prediction not run" in block
    # a section without its parts, and a file without the section: "not run"
    bare = SIGNATURE + "\n\n" + _PAPER_SECTION[:_PAPER_SECTION.index("### Table I")] + \
        "<!-- /results:paper paper s1000 x100 faults x36 dynamics x36 -->\n"
    assert "Table I: not run." in results.headline_markdown(bare)
    assert "no section" in results.headline_markdown(SIGNATURE + "\n") and "not run" in results.headline_markdown("")


def test_readme_headline_markers_are_checked():
    text = f"a\n{results.HEADLINE_OPEN}\nold\n{results.HEADLINE_CLOSE}\nb\n"
    assert results.readme_headline(text) == "old"
    assert results.replace_headline(text, "new") == f"a\n{results.HEADLINE_OPEN}\n\nnew\n\n{results.HEADLINE_CLOSE}\nb\n"
    assert results.readme_headline("no markers") is None
    with pytest.raises(ResultsFileError, match=r"README.md:2: the headline needs one"):
        results.readme_headline(f"a\n{results.HEADLINE_OPEN}\nb\n")
    with pytest.raises(ResultsFileError, match="no '<!-- headline:paper -->' line"):
        results.replace_headline("plain", "x")


def test_readme_headline_matches_docs_results():
    """The README's headline is what docs/results.md's paper section renders: re-make it with
    ``aprebot paper --results docs/results.md`` (it rewrites the block) rather than by hand."""
    root = Path(__file__).resolve().parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    block = results.readme_headline(readme)
    assert block is not None, "README.md has no <!-- headline:paper --> block"
    assert block == results.headline_markdown((root / results.RESULTS_FILE).read_text(encoding="utf-8"),
                                              results.RESULTS_FILE), \
        "README.md's headline differs from docs/results.md's paper section: redraw it (results.update_readme)"


def test_a_generic_bench_results(run_cli, tmp_path, monkeypatch):
    """A bench without its own tables (here ``skills``, measured by a stand-in): its top-level
    figures as a table and the lines it prints."""
    import aprebot.eval.bench.skills as skills

    monkeypatch.setattr(skills, "bench_skills", lambda *a, **k: {"entries": 3, "seed": 0, "rtf": 1.5, "per": {}})
    monkeypatch.setattr(skills, "format_bench_skills", lambda r: f"skills bench: {r['entries']} entries")
    path = tmp_path / "results.md"
    rc, printed, err = run_cli("bench", "skills", "--entries", 3, "--json", "--results", path)
    assert rc == 0, err
    sec = body_of(path.read_text(), "bench skills entries=3 seed=0")
    assert "| rtf | 1.5 |" in sec and "skills bench: 3 entries" in sec


@pytest.mark.parametrize("what, module, func, argv, needles", [
    ("sim", "aprebot.eval.bench.sim", "bench_sim", ["--seconds", "0.3"],
     ["| rtf_full | 0.79x | 0.016 | 0.016 | >= 0.035: NOT met |", "| rtf_fast |", "Ceiling: 49.79x real time",
      "| prediction |"]),
    ("perception", "aprebot.eval.bench.perception", "bench_perception",
     ["--scenario", "clutter_walk", "--frames", "3", "--warmup", "1", "--runtime-s", "1"],
     ["| clutter_walk | 3 | 2744 |", "| clutter_walk | 15.18 | <= 10 |", "Camera pipeline", "| runtime | 5.074 |",
      "runtime/reference 1.17x", "| clutter_walk | 15.18 | 30.36 | 0.500 |", "half its frame period is 33.3 ms"]),
])
def test_bench_sim_and_perception_results(run_cli, tmp_path, monkeypatch, what, module, func, argv, needles):
    """On figures a real tiny run printed (tests/data/results/bench_*.json; measuring takes a
    subprocess and ~20 s): the bench prints them as it does (its own formatter), then its tables."""
    import importlib
    import json

    res = json.loads((REPO / "tests" / "data" / "results" / f"bench_{what}.json").read_text())
    monkeypatch.setattr(importlib.import_module(module), func, lambda *a, **k: res)
    path = tmp_path / "results.md"
    rc, printed, err = run_cli("bench", what, *argv, "--results", path)
    assert rc == 0, err
    assert printed.strip()  # what it prints without --json
    key = sections(path.read_text())[0]
    assert key.startswith(f"bench {what} ") and ("seconds=0.3" in key or "frames=3" in key)
    sec = body_of(path.read_text(), key)
    for needle in needles:
        assert needle in sec, needle


def test_eval_markdown_with_the_dodgeability_oracle():
    from aprebot.eval.missions.metrics import summarize
    from aprebot.eval.results import eval_markdown

    rows = [fake_eval_trial({"index": i, "base_seed": 0, "method": "aprebot", "perception": "privileged"})
            for i in range(4)]
    for r in rows:
        r["feasibility"] = {"primitives": "reference", "applicable": True, "threat": True,
                            "delays": {"0": {"dodgeable": True, "by": ["hop"], "best_clearance_m": 0.2,
                                             "outcome": None if r["success"] else "wrong_choice"}}}
    text = eval_markdown(summarize(rows))
    assert "reference set reference; 4 trial(s)" in text and "| delay | 0 s |" in text
    assert "| dodgeable | 100.0 % |" in text and "| won of those | 75.0 % |" in text
    assert "| lost, wrong choice | 1 |" in text


def test_rewriting_sections_leaves_the_file_as_it_was(tmp_path):
    """Writing the same sections again gives the same bytes: no blank line gathers between them."""
    from aprebot.eval.results import write_section

    path = tmp_path / "results.md"
    for key in ("a", "b", "c"):
        write_section(path, key, f"section {key}", f"body of {key}\n\n| x |\n|---|\n| 1 |", ["bench", key])
    first = path.read_text()
    for _ in range(3):
        for key in ("b", "a", "c"):
            write_section(path, key, f"section {key}", f"body of {key}\n\n| x |\n|---|\n| 1 |", ["bench", key])
    again = path.read_text()
    strip = lambda text: "\n".join(line for line in text.split("\n") if not line.startswith("- date:"))  # noqa: E731
    assert strip(again) == strip(first)
    assert "\n\n\n" not in again
