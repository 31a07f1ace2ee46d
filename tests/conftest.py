"""Fixtures and hooks for every test: the default config (``cfg``), aprebot's command line in this
process (``run_cli``), controllers on the shipped trees, the rendering rule (``gl``). What tests
import by name (scripted frames, the fake robot, ``on_ci``) is in testkit.py; tests/sim/conftest.py
adds the simulator's."""

from __future__ import annotations

import pytest

from aprebot.config import load_config
from testkit import controller, no_gl, on_ci

pytest_plugins = ["pytester"]  # tests/test_rendering_rule.py runs pytest on a generated test


@pytest.fixture(scope="session")
def cfg():
    """The default effective config (config/default.yaml and each wing's defaults), loaded once: a
    Config is immutable, so every test may share it. A test that needs overlays or ``--set``s
    calls ``load_config`` itself."""
    return load_config()


@pytest.fixture
def run_cli(capsys):
    """``run_cli(*argv)`` runs ``aprebot`` in this process with ``argv`` (each made a str) and
    returns (exit code, stdout, stderr) of that call."""
    from aprebot.cli.main import main

    def run(*argv) -> tuple[int, str, str]:
        rc = main([str(a) for a in argv])
        out, err = capsys.readouterr()
        return rc, out, err

    return run


@pytest.fixture(autouse=True)
def _default_logging():
    """Every test starts with the default logging (warning level, text on stderr): a command run
    with ``--log-level error`` in one test must not silence the log another test reads."""
    from aprebot.core.log import configure_logging

    configure_logging()
    yield


@pytest.fixture
def make_controller():
    return controller


# ---------------------------------------------------------------- rendering: one rule
#
# A test that needs an OpenGL context (the RGB-D camera, the detector renders, videos) takes the
# ``gl`` fixture. Where no context can be made, it skips with the reason and the packages to
# install; under CI=true it FAILS instead, so a CI without rendering never goes green with the
# camera path untested. A test that meets the simulator's "no OpenGL context" error without the
# fixture gets the same treatment (pytest_runtest_makereport below).

@pytest.fixture(scope="session")
def gl():
    from aprebot_sim.sensors.camera import gl_available

    ok, message = gl_available()
    if not ok:
        no_gl(message)
    return message


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if call.excinfo is None or rep.outcome != "failed" or on_ci():
        return
    from aprebot.robot.interface import RobotError

    exc = call.excinfo.value
    if isinstance(exc, RobotError) and "could not open an OpenGL context" in str(exc):  # opengl_error's text
        rep.outcome = "skipped"
        rep.longrepr = (str(item.path), item.location[1] or 0, f"Skipped: no OpenGL rendering: {exc}")
