"""The Omni baseline's training environment (reduced LiDAR, velocity actions) and its training command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot.methods.omni_features import K_PROX, N_OBS, SCALE_M
from aprebot.train.omni.env import OmniEnv, cast_rays, sample_omni_engagement
from aprebot.train.settings import OmniEnvSettings


def test_cast_rays_hits_a_sphere_at_its_surface():
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    centre = np.array([[3.0, 1.0, 0.5]])
    pts = cast_rays(np.zeros(3), dirs, centre, 0.3)
    assert len(pts) > 10
    assert np.linalg.norm(pts - centre, axis=1) == pytest.approx(0.3, abs=1e-9)
    # the visible side only: every hit faces the origin
    assert np.all(np.einsum("ij,ij->i", pts - centre, -pts) > 0)
    assert len(cast_rays(np.zeros(3), dirs[dirs[:, 0] < -0.5], centre, 0.3)) == 0


def test_the_reduced_lidar_sees_the_obstacle_where_it_is():
    env = OmniEnv(OmniEnvSettings(randomise=False), seed=3)
    env.reset(3, engagement=lambda r, xy, yaw, c: sample_omni_engagement(r, xy, yaw, c, env.cfg, from_rad=0.0,
                                                                          kind="human"))
    eng = env.env.eng
    pts = env.history.frames()[0]
    assert len(pts) > 20
    p, _ = eng.state(0.0)
    horiz = np.hypot(pts[:, 0] - p[0], pts[:, 1] - p[1])
    assert np.all(horiz < eng.radius_m + 0.1)  # on the person's capsule
    assert pts[:, 2].min() > env.cfg.ground_cut_m
    obs = env.observe()
    assert obs.shape == (N_OBS,)
    ahead = obs[:K_PROX * 4].reshape(-1, 4)  # proximal rows of the newest frame (the person is > 2.5 m)
    dist = obs[K_PROX * 4:(K_PROX + 16) * 4].reshape(-1, 4)
    assert ahead[:, 3].sum() + dist[:, 3].sum() > 0
    seen = dist[dist[:, 3] > 0][:, :2] * SCALE_M
    assert np.all(seen[:, 0] > 1.0) and np.all(np.abs(np.arctan2(seen[:, 1], seen[:, 0])) < 0.4)  # ahead


def _oracle_side_step(env: OmniEnv) -> np.ndarray:
    """Step perpendicular to the obstacle's path, away from it, at full speed (uses the truth)."""
    e = env.env
    p, v = e.eng.state(e.t)
    base, yaw = e.go2.base_position(e.data), e.go2.base_yaw(e.data)
    u = v[:2] / max(np.linalg.norm(v[:2]), 1e-9)
    rel = base[:2] - p[:2]
    side = rel - (rel @ u) * u
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-3 else np.array([-u[1], u[0]])
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * side[0] + s * side[1], -s * side[0] + c * side[1]])


@pytest.mark.integration
def test_standing_is_hit_and_stepping_aside_is_not():
    """The task is hard to ignore and possible to solve with velocity commands."""
    env = OmniEnv(seed=11)
    hits = {"stand": 0, "oracle": 0}
    n = 12
    for policy in hits:
        for k in range(n):
            env.reset(500 + k)
            done = False
            while not done:
                a = np.zeros(2) if policy == "stand" else _oracle_side_step(env)
                _, _, done, info = env.step(a)
            hits[policy] += info["engagement"]["hit"]
    assert hits["stand"] >= n // 2
    assert hits["oracle"] <= 1


@pytest.mark.integration
def test_train_omni_quick_resumes_and_makes_a_usable_method(tmp_path):
    from aprebot.cli.main import main
    from aprebot.config import load_config
    from aprebot.core.frames import rig_from_config
    from aprebot.methods import check_method

    out = tmp_path / "omni.onnx"
    args = ["train", "omni", "--quick", "--distractors", "0.3", "--out", str(out), "--run-dir", str(tmp_path / "run"),
            "--json"]
    assert main(args) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["steps"] >= 256 and set(card["held_out"]) == {"omni", "stand_still"}
    from aprebot.core.model_hash import check_model_hash, file_sha256

    assert card["sha256"] == file_sha256(out) == check_model_hash(out)  # the card holds the model's hash
    assert (tmp_path / "omni_curve.png").is_file() and out.with_suffix(".md").is_file()
    assert main(args) == 0  # resumes with nothing left to do
    cfg = load_config(sets=[f"omni.model={out}"])
    method = check_method("omni").factory(cfg, rig_from_config(cfg))
    assert method.name == "omni"


@pytest.mark.integration
def test_a_distractor_rewards_standing_still():
    """A person who is no threat: fleeing it costs, standing costs nothing, nobody is hit."""
    env = OmniEnv(OmniEnvSettings(distractor_fraction=1.0), seed=5)
    returns = {}
    for name, a in (("stand", np.zeros(2)), ("flee", np.array([-1.0, 0.0]))):
        total = 0.0
        for k in range(3):
            env.reset(700 + k)
            assert env.distractor
            done = False
            while not done:
                _, r, done, info = env.step(a)
                total += r
            assert info["engagement"]["kind"] == "distractor" and not info["engagement"]["hit"]
        returns[name] = total
    assert returns["stand"] > returns["flee"] + 5.0


def _settle_after_pass(env: OmniEnv, obs) -> np.ndarray:
    """The oracle side step until the obstacle has passed, then a zero command."""
    return np.zeros(2) if env.env.passed_at is not None else _oracle_side_step(env)


@pytest.mark.integration
def test_a_threat_episode_outlasts_the_pass_and_ends_only_when_the_robot_is_still():
    """No stop is forced at the pass: a policy that stops ends settled, one that goes on moving
    runs to the tail's end unsettled and earns less."""
    cfg = OmniEnvSettings()
    env = OmniEnv(cfg, seed=21)
    make = lambda r, xy, yaw, c: sample_omni_engagement(r, xy, yaw, c, env.cfg, from_rad=0.0, kind="human")  # noqa: E731
    out = {}
    for name in ("stop", "keep_going"):
        obs = env.reset(21, engagement=make)
        done, total, last_speed = False, 0.0, None
        while not done:
            a = _settle_after_pass(env, obs) if name == "stop" else _oracle_side_step(env)
            obs, r, done, info = env.step(a)
            total += r
        e, passed = info["engagement"], env.env.passed_at
        assert not e["hit"] and not e["fallen"] and passed is not None
        out[name] = (total, e, env.env.t, passed)
    total, e, t_end, passed = out["stop"]
    assert e["settled"] and e["t_settle_s"] is not None
    assert t_end >= passed + cfg.settle_hold_s - 1e-9  # it was still for the hold after the pass
    assert t_end < passed + cfg.tail_s
    total_go, e_go, t_go, passed_go = out["keep_going"]
    assert not e_go["settled"] and e_go["t_settle_s"] is None
    assert t_go == pytest.approx(passed_go + cfg.tail_s, abs=0.05)  # the tail ran out
    assert total > total_go + cfg.settle_bonus  # stopping pays the bonus, moving on pays it back and more


def test_no_threat_kinds_ball_at_rest_and_standing_person_stay_put():
    from aprebot.train.omni.env import DISTRACTOR_KINDS, sample_distractor

    rng = np.random.default_rng(4)
    base = np.array([1.0, -2.0])
    ball = sample_distractor(rng, base, 0.3, "ball_at_rest")
    p0, v0 = ball.state(0.0)
    p3, v3 = ball.state(3.0)
    assert ball.kind == "ball" and np.allclose(p0, p3) and np.allclose(v3, 0.0)
    assert p0[2] == pytest.approx(ball.radius_m) and 0.6 <= np.linalg.norm(p0[:2] - base) <= 4.0
    person = sample_distractor(rng, base, 0.3, "standing")
    assert person.kind == "human" and np.allclose(person.state(2.0)[0], person.state(0.0)[0])
    assert 1.2 <= np.linalg.norm(person.p0[:2] - base) <= 5.0
    walker = sample_distractor(rng, base, 0.3, "walk_past")
    u = walker.v0[:2] / np.linalg.norm(walker.v0[:2])
    rel = base - walker.p0[:2]
    assert 1.2 - 1e-9 <= abs(rel[0] * u[1] - rel[1] * u[0]) <= 3.0 + 1e-9  # its path misses the base
    kinds = {sample_distractor(rng, base, 0.0).kind for _ in range(40)}
    assert kinds == {"ball", "human"} and set(DISTRACTOR_KINDS) == {"walk_past", "standing", "ball_at_rest"}
    with pytest.raises(ValueError, match="distractor kind 'sofa'"):
        sample_distractor(rng, base, 0.0, "sofa")


@pytest.mark.integration
def test_held_out_stop_rate_tells_a_policy_that_stops_from_one_that_never_does():
    from aprebot.train.omni.ppo import evaluate_omni

    cfg = OmniEnvSettings(distractor_fraction=0.999)  # no-threat episodes only (the sampler draws below it)
    still = evaluate_omni(lambda o: np.zeros(2), 6, seed=123, env_cfg=cfg)
    moving = evaluate_omni(lambda o: np.array([0.0, 1.0]), 6, seed=123, env_cfg=cfg)
    assert still["stop_rate"] == 1.0 and still["dodge_rate"] == 1.0
    assert moving["stop_rate"] == 0.0
    assert set(still["by_kind"]) <= {"walk_past", "standing", "ball_at_rest"}
    assert all(v["stop_rate"] == 1.0 for v in still["by_kind"].values())
