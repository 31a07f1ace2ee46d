"""The dodge bench's own ceiling: a case is dodgeable when some reference motion clears it from
the case's fork, and a policy's ``of_ceiling`` is its dodge rate over those cases."""

from __future__ import annotations

import json

import pytest

from aprebot.train.reflex import bench
from aprebot.train.reflex.bench import case_ceiling, case_id, of_ceiling
from aprebot.train.reflex.env import ReflexEnv
from aprebot.train.settings import ReflexEnvSettings
from aprebot_sim.oracle.primitives import load_primitive_set

#: A ball at body height from the front, 4 m/s: standing is hit, a lateral hop clears it (seed 3).
BODY_FRONT = {"kind": "ball", "speed_m_s": 4.0, "from": "front", "height": "body", "height_m": 0.3}
HIGH_LEFT = {"kind": "ball", "speed_m_s": 6.0, "from": "left", "height": "high", "height_m": 0.45}


@pytest.fixture(scope="module")
def ref():
    return {p.name: p for p in load_primitive_set("ref-v1").primitives}


@pytest.mark.integration
def test_a_case_standing_is_hit_by_and_a_hop_clears_is_dodgeable(ref):
    env = ReflexEnv(ReflexEnvSettings(randomise=False), seed=0)
    alone = case_ceiling(env, BODY_FRONT, 3, [ref["stand"]])
    assert (alone["dodgeable"], alone["cleared_by"], alone["rollouts"]) == (False, None, 1)
    assert alone["sim_s"] < 0.8  # the rollout stopped at the hit, not at the engagement's end
    both = case_ceiling(env, BODY_FRONT, 3, [ref["stand"], ref["hop_left_i1_t0"], ref["crouch_i1_t0"]])
    assert both["dodgeable"] and both["cleared_by"] == "hop_left_i1_t0"
    assert both["rollouts"] == 2  # the first motion that clears ends the search


@pytest.mark.integration
def test_the_fork_is_the_same_for_every_motion(ref):
    """Each motion starts from a fresh reset to the case's trigger state: the result of a motion
    does not depend on what was tried before it."""
    env = ReflexEnv(ReflexEnvSettings(randomise=False), seed=0)
    first = case_ceiling(env, BODY_FRONT, 3, [ref["hop_left_i1_t0"]])
    after = case_ceiling(env, BODY_FRONT, 3, [ref["walk_front"], ref["stand"], ref["hop_left_i1_t0"]])
    assert first["cleared_by"] == after["cleared_by"] == "hop_left_i1_t0"


def test_of_ceiling_is_the_dodge_rate_over_the_dodgeable_cases():
    dodged = [True, True, False, False, True, True]
    dodgeable = [True, False, True, False, False, True]
    assert of_ceiling(dodged, dodgeable) == (pytest.approx(2 / 3, abs=1e-4), 2)  # 2 of 3; 2 dodged beyond it
    assert of_ceiling([True, False], [False, False]) == (None, 1)  # nothing dodgeable: no share
    assert of_ceiling([], []) == (None, 0)
    with pytest.raises(ValueError, match="2 policy rows against 1"):
        of_ceiling([True, True], [True])


@pytest.mark.integration
def test_bench_reflex_reports_the_ceiling_and_of_ceiling(monkeypatch, capsys):
    from aprebot.cli.main import main

    monkeypatch.setattr(bench, "dodge_grid", lambda: [dict(BODY_FRONT), dict(HIGH_LEFT)])
    assert main(["bench", "reflex", "--policy", "analytic_sidestep", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    c = res["ceiling"]
    assert c["primitives"] == "ref-v2" and c["motions"] == 45 and len(c["sha256"]) == 64
    assert set(c["cases"]) == {case_id(BODY_FRONT), case_id(HIGH_LEFT)} == {"ball_4_front_body", "ball_6_left_high"}
    assert 0.0 <= c["dodgeable"] <= 1.0 and 2 <= c["rollouts"] <= 2 * 39 and c["wall_s"] >= 0
    p = res["policies"]["analytic_sidestep"]
    assert set(c["by_case"]) == set(p["dodge_rate_by_case"]) == {"ball_body", "ball_high"}
    assert c["dodgeable"] == pytest.approx(sum(v is not None for v in c["cases"].values()) / 2)
    assert "of_ceiling" in p and "beyond_ceiling" in p and res["wall_s"] > 0
    if c["dodgeable"]:
        assert 0.0 <= p["of_ceiling"] <= 1.0
    # the text report names the set and the share of the ceiling
    assert main(["bench", "reflex", "--policy", "analytic_sidestep"]) == 0
    out = capsys.readouterr().out
    assert "ceiling:" in out and "ref-v2" in out and "of ceil" in out


@pytest.mark.integration
def test_an_unregistered_default_is_skipped_but_an_asked_for_one_is_an_error(monkeypatch, capsys, cfg):
    monkeypatch.setattr(bench, "dodge_grid", lambda: [dict(BODY_FRONT)])
    monkeypatch.setattr(bench, "DEFAULT_POLICIES", ("not_written_yet", "analytic_sidestep"))
    res = bench.bench_reflex(cfg, ceiling=False)
    assert list(res["policies"]) == ["analytic_sidestep"] and res["skipped"] == ["not_written_yet"]
    assert "'not_written_yet' is not registered" in capsys.readouterr().err
    assert "ceiling" not in res and "of_ceiling" not in res["policies"]["analytic_sidestep"]
    with pytest.raises(ValueError, match="unknown reflex policy 'not_written_yet'"):
        bench.bench_reflex(cfg, ["not_written_yet"], ceiling=False)
