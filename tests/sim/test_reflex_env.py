"""The reflex's PPO environment: engagements behave as specified, the skills solve the cases they
are for, the training command runs, checkpoints and resumes, and the benches report their keys."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot.core.skills import SkillCommand
from aprebot.decision.reflex.features import N_ACTIONS, N_OBS
from aprebot.train.reflex.env import ReflexEnv, sample_engagement
from aprebot.train.settings import ReflexEnvSettings


def _fixed(**kw):
    return lambda rng, xy, yaw, cfg: sample_engagement(rng, xy, yaw, cfg, offset_m=0.0, ttc_s=0.6, vz_aim_m_s=0.0, **kw)


def _play(env, seed, engagement, skill_first):
    obs = env.reset(seed, engagement=engagement)
    assert obs.shape == (N_OBS,) and np.all(np.isfinite(obs))
    done, first, info = False, True, {}
    while not done:
        robot, target, beta = env._last
        skill = skill_first if first and beta >= env.cfg.trigger_beta else None
        first = first and skill is None
        _, _, done, info = env.step_command(skill, np.zeros(2))
    return info["engagement"]


def test_ball_is_ballistic_and_arrives_when_asked():
    cfg = ReflexEnvSettings()
    eng = sample_engagement(np.random.default_rng(3), np.array([1.0, 2.0]), 0.3, cfg, kind="ball", speed_m_s=6.0,
                            from_rad=math.pi / 2, height_m=0.3, offset_m=0.0, ttc_s=0.6)
    p, v = eng.state(0.6)
    assert p[:2] == pytest.approx([1.0, 2.0], abs=1e-6) and p[2] == pytest.approx(0.3, abs=1e-6)
    assert float(np.hypot(*v[:2])) == pytest.approx(6.0)
    # it came from the robot's left (yaw 0.3 + 90°)
    p0, _ = eng.state(0.0)
    assert math.atan2(p0[1] - 2.0, p0[0] - 1.0) == pytest.approx(0.3 + math.pi / 2, abs=1e-6)
    # gravity, and bounces keep it above the floor
    assert all(eng.state(t)[0][2] >= eng.radius_m - 1e-9 for t in np.linspace(0, 3, 61))
    stick = sample_engagement(np.random.default_rng(3), np.zeros(2), 0.0, cfg, kind="stick", speed_m_s=2.0,
                              from_rad=0.0, height_m=0.2, offset_m=0.0, ttc_s=0.5)
    assert stick.state(0.5)[0][:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert stick.state(stick.t_stop_s + 0.3)[1][0] > 0  # pulled back


@pytest.mark.integration
def test_skills_solve_their_cases_where_standing_still_does_not():
    """A ball over the robot's back (0.5 m) is ducked, a ball at body height from the front is
    hopped out of; standing (walking at zero) is hit by both. (A ball from the side at body
    height cannot be sidestepped — the hop moves along its path — and backing off 0.4 m in 0.6 s
    is beyond the back-off: the learned reflex has to find what works where.)"""
    env = ReflexEnv(ReflexEnvSettings(randomise=False), seed=0)
    high = _fixed(kind="ball", speed_m_s=6.0, from_rad=0.0, height_m=0.5, radius_m=0.1)
    body = _fixed(kind="ball", speed_m_s=4.0, from_rad=0.0, height_m=0.3, radius_m=0.1)
    assert _play(env, 1, high, None)["hit"]
    assert not _play(env, 1, high, SkillCommand("crouch", 1.0, 1.0))["hit"]
    assert _play(env, 3, body, None)["hit"]
    for direction in (1.0, -1.0):
        assert not _play(env, 3, body, SkillCommand("hop", direction, 1.0))["hit"]


def test_env_rewards_are_the_composite_terms():
    env = ReflexEnv(ReflexEnvSettings(), seed=5)
    env.reset(5)
    rng = np.random.default_rng(0)
    done, total = False, 0.0
    while not done:
        _, r, done, info = env.step(rng.uniform(-1, 1, N_ACTIONS))
        assert set(info["terms"]) == {"safe", "dir", "ene", "stab", "rec"}
        assert r == pytest.approx(sum(info["terms"].values()))
        total += r
    assert "engagement" in info and info["engagement"]["energy_j"] > 0


@pytest.mark.integration
def test_train_reflex_quick_resumes_and_exports(tmp_path):
    from aprebot.cli.main import main

    out = tmp_path / "reflex.onnx"
    run = tmp_path / "run"
    args = ["train", "reflex", "--quick", "--out", str(out), "--run-dir", str(run), "--json"]
    assert main(args) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["steps"] >= 256 and card["held_out"]["learned"]["episodes"] == 10
    from aprebot.core.model_hash import check_model_hash, file_sha256

    assert card["sha256"] == file_sha256(out) == check_model_hash(out)  # the card holds the model's hash
    assert f"`{card['sha256']}`" in out.with_suffix(".md").read_text()
    assert set(card["final_reward_terms"]) == {"safe", "dir", "ene", "stab", "rec"}
    assert out.with_name("reflex_curve.png").stat().st_size > 1000
    progress = json.loads((run / "progress.json").read_text())
    assert progress["curve"] and (run / "checkpoint.zip").is_file()
    # the same command again resumes: nothing left to train, the same steps
    assert main(args) == 0
    again = json.loads(out.with_suffix(".json").read_text())
    assert again["steps"] == card["steps"]
    from aprebot.decision.reflex.learned import LearnedReflex
    from aprebot.decision.reflex.analytic import AnalyticSidestepReflex

    assert LearnedReflex(out, AnalyticSidestepReflex(1.0, 0.3)).loaded


@pytest.mark.integration
def test_bench_train_env_reports_the_ratio(capsys):
    from aprebot.cli.main import main

    assert main(["bench", "train-env", "--seconds", "2", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {"env_steps_per_s", "env_rtf", "physics_rtf", "ratio"} <= set(res)
    assert res["ratio"] == pytest.approx(res["env_rtf"] / res["physics_rtf"], rel=0.01)
    assert 0 < res["ratio"] < 1.5


@pytest.mark.integration
def test_bench_reflex_grid_and_keys(capsys):
    from aprebot.cli.main import main
    from aprebot.train.reflex.bench import dodge_grid

    grid = dodge_grid()
    assert len(grid) == 4 * (3 * 3 + 2)  # 4 sides x (3 speeds x 3 heights + 2 stick heights)
    assert main(["bench", "reflex", "--policy", "analytic_sidestep", "--policy", "learned", "--no-ceiling",
                 "--json"]) == 0  # the ceiling: tests/sim/test_bench_ceiling.py
    res = json.loads(capsys.readouterr().out)
    assert res["cases"] == len(grid) and "ceiling" not in res
    for name in ("analytic_sidestep", "learned"):
        p = res["policies"][name]
        assert 0.0 <= p["dodge_rate"] <= 1.0 and p["falls"] >= 0
        assert set(p["t_clear_s"]) == {"median", "p90", "never"} and p["energy_j"]["mean"] > 0
    assert res["policies"]["analytic_sidestep"]["skills"] == {}  # the analytic reflex never leaves the gait
    assert main(["bench", "reflex", "--policy", "nope"]) == 2
