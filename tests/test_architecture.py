"""The package's shape, checked by tools rather than by review: import rules (import-linter), the
runtime installing and running alone, module sizes, the package list."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PURELIB = sysconfig.get_paths()["purelib"]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))

#: What the runtime must never import, directly or through another module.
HEAVY = ("torch", "mujoco", "mujoco_lidar", "matplotlib", "motmetrics", "onnx")

README_TICK = ('{"t": 0.1, "robot": {"p": [0, 0, 0.3], "v": [0, 0, 0], "yaw": 0.0}, "lidar_tracks": '
               '[{"id": 3, "p": [-3, 0.2, 0.9], "v": [0.6, 0, 0], "r": 0.3}], "camera_tracks": []}\n')


def test_import_contracts_hold():
    """`lint-imports` (contracts in pyproject.toml): the runtime never imports the wings, the
    simulator, torch, MuJoCo or matplotlib; the simulator never imports eval/train/cli; layers;
    no cycles between sibling packages or modules."""
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    assert exe, "import-linter is not installed (it is in the [test] extra)"
    names = [c["name"] for c in PYPROJECT["tool"]["importlinter"]["contracts"]]
    assert len(names) >= 4 and any("cycles" in n for n in names)
    proc = subprocess.run([exe, "--no-cache"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"Contracts: {len(names)} kept, 0 broken" in proc.stdout, proc.stdout


def _packages_on_disk() -> set[str]:
    found = set()
    for root, name in (("aprebot", "aprebot"), ("sim", "aprebot_sim")):
        for init in (REPO / root).rglob("__init__.py"):
            rel = init.parent.relative_to(REPO / root)
            found.add(".".join([name, *rel.parts]))
    return found


def test_every_package_folder_is_installed():
    """pyproject lists the packages by hand (find cannot follow sim/ -> aprebot_sim): same set."""
    assert set(PYPROJECT["tool"]["setuptools"]["packages"]) == _packages_on_disk()
    assert PYPROJECT["tool"]["setuptools"]["package-dir"]["aprebot_sim"] == "sim"


def test_runtime_dependencies_exclude_the_heavy_parts():
    deps = " ".join(PYPROJECT["project"]["dependencies"]).lower()
    for heavy in ("torch", "mujoco", "matplotlib", "motmetrics", "onnx>", "onnx="):
        assert heavy not in deps, heavy
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert {"sim", "eval", "train", "all", "test"} <= set(extras)


def test_modules_are_small_and_the_package_root_is_nearly_empty():
    big = {str(p.relative_to(REPO)): n for p in [*REPO.glob("aprebot/**/*.py"), *REPO.glob("sim/**/*.py")]
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > 800}
    assert not big, f"modules over 800 lines: {big}"
    root = sorted(p.name for p in (REPO / "aprebot").glob("*.py"))
    assert len(root) <= 4, root


# ---------------------------------------------------------------- the runtime alone


def _base_requirements(dist: importlib.metadata.Distribution) -> list[str]:
    out = []
    for req in dist.requires or ():
        body, _, marker = req.partition(";")
        if "extra" in marker:
            continue
        name = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", body)
        if name:
            out.append(name.group(1))
    return out


def _runtime_site(tmp: Path) -> Path:
    """A folder that looks like the site-packages of `pip install .` (no extras): aprebot and
    the closure of its runtime requirements, linked from this environment's site-packages."""
    site = tmp / "site-packages"
    site.mkdir()
    todo, seen = ["aprebot"], set()
    while todo:
        name = todo.pop()
        key = name.lower().replace("_", "-")
        if key in seen:
            continue
        seen.add(key)
        # from the environment's site-packages (not a source tree's *.egg-info on sys.path)
        dist = next(iter(importlib.metadata.distributions(name=name, path=[PURELIB])), None)
        if dist is None:
            continue  # a requirement for another platform or Python
        todo += _base_requirements(dist)
        base = Path(dist.locate_file(""))
        for f in dist.files or ():
            parts = Path(f).parts
            if not parts or parts[0] == ".." or parts[0] == "__pycache__":
                continue
            link = site / parts[0]
            if not link.exists():
                link.symlink_to(base / parts[0])
    for heavy in HEAVY:
        assert not (site / heavy).exists(), f"the runtime's requirements pull {heavy}"
    return site


_PROBE = r"""
import contextlib, io, json, site, sys
site.addsitedir(sys.argv[1])
import importlib.util
from aprebot.cli.main import main

def run(args, stdin=""):
    out, err = io.StringIO(), io.StringIO()
    sys.stdin = io.TextIOWrapper(io.BytesIO(stdin.encode()), encoding="utf-8")
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(args)
        except SystemExit as exc:
            rc = exc.code
    return {"rc": rc, "out": out.getvalue(), "err": err.getvalue()}

tree, tick = sys.argv[2], sys.argv[3]
res = {
    "importable": {m: importlib.util.find_spec(m) is not None for m in sys.argv[4].split(",")},
    "validate": run(["tree", "validate", tree]),
    "show": run(["tree", "show", tree]),
    "replay": run(["tree", "replay", "--tree", tree, "--ticks", "-"], tick),
    "config": run(["config", "show", "--set", "sim.fall_height_m=0.2"]),
    "bad_sim_key": run(["config", "show", "--set", "sim.fall_heigth_m=0.2"]),
    "run": run(["run", "--no-plot"]),
    "train": run(["train", "detector"]),
}
res["loaded"] = sorted(m for m in sys.argv[4].split(",") if m in sys.modules)
print(json.dumps(res))
"""


@pytest.mark.integration
def test_the_runtime_alone_runs_the_tree_tools_and_names_the_missing_extras(tmp_path):
    """With only what `pip install .` installs on sys.path (no torch, no MuJoCo, no matplotlib):
    tree validate / show / replay and config show work, the simulator's config keys are accepted
    but dormant, and a command that needs an extra says which one in one line (exit 2)."""
    site = _runtime_site(tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    proc = subprocess.run(
        [sys.executable, "-S", "-c", _PROBE, str(site), str(REPO / "trees" / "aprebot.yaml"), README_TICK,
         ",".join(HEAVY)],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert not any(res["importable"].values()), res["importable"]  # the restriction is real
    assert res["loaded"] == []
    for cmd in ("validate", "show", "replay", "config"):
        assert res[cmd]["rc"] == 0, (cmd, res[cmd])
    decision = json.loads(res["replay"]["out"])
    assert decision["behaviour"] == "reorient" and decision["target_id"] == 3 and decision["yaw_rate"] == 2.0
    shown = res["config"]["out"]
    assert "\nthreat:" in shown and "\nlidar_tracking:" in shown
    assert "\nsim:" not in shown and "video_fps" not in shown  # dormant: the simulator is not installed
    assert "stale_odometry_s" in shown  # the runtime's part of `mission`
    assert res["bad_sim_key"]["rc"] == 2 and "did you mean 'sim.fall_height_m'" in res["bad_sim_key"]["err"]
    for cmd, extra in (("run", "aprebot[sim]"), ("train", "aprebot[sim,train]")):
        err = res[cmd]["err"].strip()
        assert res[cmd]["rc"] == 2 and "\n" not in err and extra in err and "Traceback" not in err, (cmd, err)


def test_with_the_simulator_installed_its_sections_are_active(cfg):
    assert cfg.get("sim.fall_height_m") == pytest.approx(0.15)
    assert "sim.yaml:" in cfg.source("mission.video_fps")
    assert "default.yaml:" in cfg.source("mission.stale_odometry_s")


@pytest.mark.slow
def test_pip_install_dot_in_a_fresh_venv_has_no_heavy_parts(tmp_path):
    """The real thing (slow: it downloads the runtime's wheels): `pip install .` into a new
    virtual environment pulls no torch, MuJoCo or matplotlib and runs the README's replay."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    build = tmp_path / "src"
    shutil.copytree(REPO, build, ignore=shutil.ignore_patterns(".venv", ".git", "runs", "*.egg-info", "build",
                                                                "__pycache__"))
    proc = subprocess.run([str(py), "-m", "pip", "install", "--quiet", str(build)], capture_output=True, text=True,
                          timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    listed = subprocess.run([str(py), "-m", "pip", "list", "--format=json"], capture_output=True, text=True,
                            check=True).stdout
    names = {p["name"].lower() for p in json.loads(listed)}
    assert not names & {"torch", "mujoco", "mujoco-lidar", "matplotlib", "motmetrics", "onnx"}, names
    out = subprocess.run([str(venv / "bin" / "aprebot"), "tree", "replay", "--tree",
                          str(REPO / "trees" / "aprebot.yaml"), "--ticks", "-"], input=README_TICK,
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["behaviour"] == "reorient"
    run = subprocess.run([str(venv / "bin" / "aprebot"), "run"], capture_output=True, text=True, cwd=tmp_path,
                         timeout=300)
    assert run.returncode == 2 and "aprebot[sim]" in run.stderr and "Traceback" not in run.stderr
