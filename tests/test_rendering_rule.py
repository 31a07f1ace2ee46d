"""The one rule for tests that need OpenGL: skip locally with the reason, fail under CI=true."""

from __future__ import annotations

from pathlib import Path

import pytest

from testkit import no_gl


@pytest.mark.parametrize("ci", ["true", "1", "TRUE"])
def test_without_rendering_a_test_fails_under_ci(monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.fail.Exception, match="CI=true and no OpenGL rendering.*no EGL device"):
        no_gl("no EGL device")


@pytest.mark.parametrize("ci", [None, "", "false"])
def test_without_rendering_a_test_skips_locally_with_the_reason(monkeypatch, ci):
    if ci is None:
        monkeypatch.delenv("CI", raising=False)
    else:
        monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.skip.Exception, match="no OpenGL rendering: no EGL device"):
        no_gl("no EGL device")


def test_a_gl_error_without_the_fixture_gets_the_same_rule(pytester, monkeypatch):
    """A test that meets the simulator's 'no OpenGL context' error skips locally, fails on CI."""
    pytester.makeconftest((Path(__file__).parent / "conftest.py").read_text(encoding="utf-8"))
    pytester.makepyfile(test_gl="""
from aprebot.robot.interface import opengl_error

def test_renders():
    raise opengl_error("egl", "no display")  # what the simulator raises when it cannot render
""")
    monkeypatch.delenv("CI", raising=False)
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(skipped=1)
    monkeypatch.setenv("CI", "true")
    pytester.runpytest("-p", "no:cacheprovider").assert_outcomes(failed=1)
