"""The evasive skills at the joint level (the shipped, CMA-ES-optimised tables in
``aprebot/models/skills.json``), on the MuJoCo Go2 with the motors' torque–speed limit: what each
reaches, how fast, and that it hands back to the walking policy without a fall; the rig's
random entry states and dynamics; the training's quick path. ``aprebot bench skills`` measures
the skills against the goals over 100 random entries (too slow for a test)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.robot.skill_tables import SKILLS, SkillCommand, SkillError, SkillPlan, SkillPhase, plan_skill, shipped_skill_params
from aprebot.train.skills import skill_metrics
from aprebot_sim.world.skill_player import SkillRig, SkillStart

#: Held-out random entries at nominal dynamics (the optimiser scored other seeds).
STARTS = [SkillStart.random(np.random.default_rng(70_000 + k)) for k in range(3)]


@pytest.fixture(scope="module")
def rig():
    return SkillRig()


def _direction(name, k):
    return (1.0, -1.0)[k % 2] if name == "hop" else 1.0


@pytest.fixture(scope="module")
def standing(rig):
    """Each skill from standing at nominal dynamics (the hop both ways), full intensity."""
    out = {name: rig.run(SkillCommand(name, 1.0, 1.0), SkillStart.nominal()) for name in SKILLS}
    out["hop_right"] = rig.run(SkillCommand("hop", -1.0, 1.0), SkillStart.nominal())
    return out


@pytest.fixture(scope="module")
def entries(rig):
    return {name: [(_direction(name, k), rig.run(SkillCommand(name, _direction(name, k), 1.0), start))
                   for k, start in enumerate(STARTS)] for name in SKILLS}


@pytest.mark.integration
@pytest.mark.parametrize("name", SKILLS)
def test_no_skill_falls_from_standing_or_entries_and_each_hands_back_upright(standing, entries, name):
    for d, o in [(1.0, standing[name])] + entries[name]:
        assert not o.fallen, (name, d)
        tail = o.trace[o.trace[:, 0] > o.duration_s + 0.6]  # walking again, 0.6 s after the hand-back
        assert tail[:, 5].max() < 0.5 and tail[:, 3].min() > 0.2, (name, d)


@pytest.mark.integration
def test_shipped_hop_goes_025_m_to_the_commanded_side_and_dash_03_m_forward(standing):
    for key, d in (("hop", 1.0), ("hop_right", -1.0)):
        m = skill_metrics("hop", standing[key], d)
        assert not m["fallen"] and m["reach"] >= 0.25, (key, m)
    m = skill_metrics("dash", standing["dash"])
    assert not m["fallen"] and m["reach"] >= 0.3, m
    m = skill_metrics("backoff", standing["backoff"])
    assert not m["fallen"] and m["reach"] >= 0.25, m


@pytest.mark.integration
def test_crouch_lowers_the_base_to_018_m_fast_and_jump_clears_015_m(standing):
    m = skill_metrics("crouch", standing["crouch"])
    assert 0.15 < m["reach"] <= 0.18 and m["t_reach_s"] is not None and m["t_reach_s"] <= 0.25, m
    m = skill_metrics("jump", standing["jump"])
    assert 0.15 <= m["reach"] <= 0.30 and m["t_reach_s"] is not None and m["t_reach_s"] <= 0.30, m


@pytest.mark.integration
def test_hop_moves_sideways_faster_than_the_walking_policy(rig, standing):
    """From standing, the walking policy asked for its fastest sidestep (1 m/s) against the hop
    at full intensity: the hop is further 0.36 s in."""
    ref = rig.walk((0.0, 1.0, 0.0), SkillStart.nominal(), seconds=0.5)
    at = lambda o: float(np.interp(0.36, o.trace[:, 0], o.trace[:, 2]))  # noqa: E731
    assert at(standing["hop"]) > 2.0 * max(at(ref), 0.02)


def test_skill_command_refuses_bad_values():
    with pytest.raises(SkillError, match="unknown skill 'dive'"):
        SkillCommand("dive")
    with pytest.raises(SkillError, match="intensity"):
        SkillCommand("hop", 1.0, 1.5)
    with pytest.raises(SkillError, match="direction"):
        SkillCommand("hop", math.nan)


def test_dash_is_a_skill_and_its_plans_pass_the_gate():
    from aprebot.robot.go2.gate import SKILL_DISPLACEMENT_M, SafetyGate

    assert "dash" in SKILLS and SKILL_DISPLACEMENT_M["dash"][0] > 0.35
    for intensity in (0.0, 0.5, 1.0):
        plan = plan_skill(SkillCommand("dash", 1.0, intensity))
        assert isinstance(plan, SkillPlan) and all(isinstance(p, SkillPhase) for p in plan.phases)
        assert SafetyGate.plan_problem(plan) is None


def test_plans_end_in_the_standing_pose_and_intensity_scales_the_push():
    params = shipped_skill_params()
    for name in SKILLS:
        plan = plan_skill(SkillCommand(name, 1.0, 1.0), params)
        assert np.allclose(plan.phases[-1].q_rad, [0.0, 0.8, -1.5] * 4)
        assert 0.3 < plan.duration_s < 1.2
    soft, hard = (plan_skill(SkillCommand("hop", 1.0, i), params).phases[0].q_rad for i in (0.0, 1.0))
    assert np.abs(hard[0::3]).sum() > np.abs(soft[0::3]).sum()
    stand = np.array([0.0, 0.8, -1.5] * 4)
    for name in ("dash", "backoff"):
        soft, hard = (plan_skill(SkillCommand(name, 1.0, i), params).phases[0].q_rad for i in (0.0, 1.0))
        assert np.abs(hard - stand).sum() > np.abs(soft - stand).sum() > 0, name
    left, right = (plan_skill(SkillCommand("hop", d, 1.0), params).phases[0].q_rad for d in (1.0, -1.0))
    assert np.allclose(left[0::3], -right[[3, 0, 9, 6]])  # mirrored: FR<->FL, RR<->RL hips negated


def test_an_older_parameter_file_plays_its_old_table():
    """A parameter added since (the hop's second-swing time, gains) defaults to what the table
    did before: one stride when the second push is shorter than 5 ms."""
    from aprebot.robot.skill_tables import MIN_PUSH2_S, default_skill_params

    p = default_skill_params()
    p["backoff"]["push2_t"] = 0.0
    plan = plan_skill(SkillCommand("backoff"), p)
    assert len(plan.phases) == 4 and MIN_PUSH2_S > 0
    p["backoff"]["push2_t"] = 0.06
    assert len(plan_skill(SkillCommand("backoff"), p).phases) == 6


# -- the player and the rig ----------------------------------------------------------------------

def test_start_plan_plays_a_built_plan_and_refuses_while_one_runs(rig):
    import mujoco

    player, d = rig.player, rig.data
    mujoco.mj_resetData(rig.model, d)
    rig.go2.reset(d)
    plan = plan_skill(SkillCommand("crouch", 1.0, 0.5))
    refused, completed = player.refused, player.completed
    assert player.start_plan(plan, 1.0) and player.plan is plan and player.active
    assert not player.start_plan(plan, 1.1) and player.refused == refused + 1
    assert player.update(d, 1.0 + 0.01)
    assert np.allclose(d.ctrl[rig.go2.actuator_ids], plan.phases[0].q_rad)
    assert not player.update(d, 1.0 + plan.duration_s) and not player.active
    assert player.completed == completed + 1
    with pytest.raises(ValueError, match="no phases"):
        player.start_plan(SkillPlan(SkillCommand("hop")), 0.0)
    rig.restore_dynamics()


def test_skill_start_random_ranges():
    rng = np.random.default_rng(5)
    plain = [SkillStart.random(rng) for _ in range(300)]
    dyn = [SkillStart.random(rng, dynamics=True) for _ in range(300)]
    for s in plain + dyn:
        assert math.hypot(s.entry_cmd[0], s.entry_cmd[1]) <= 1.0 + 1e-9 and abs(s.entry_cmd[2]) <= 2.0
        assert 0.6 <= s.walk_s <= 1.4 and -math.pi <= s.yaw_rad <= math.pi
    for s in plain:
        assert (s.friction, s.payload_kg, s.strength, s.delay_s) == (0.8, 0.0, 1.0, 0.0)
    for s in dyn:
        assert 0.4 <= s.friction <= 1.2 and 0.0 <= s.payload_kg <= 3.0
        assert 0.8 <= s.strength <= 1.1 and 0.0 <= s.delay_s <= 0.04
    speeds = np.array([math.hypot(*s.entry_cmd[:2]) for s in plain])
    angles = np.array([math.atan2(s.entry_cmd[1], s.entry_cmd[0]) for s in plain])
    rates = np.array([s.entry_cmd[2] for s in plain])
    assert speeds.max() > 0.9 and rates.min() < -1.8 and rates.max() > 1.8
    assert np.histogram(angles, bins=4, range=(-math.pi, math.pi))[0].min() > 40  # any direction
    assert max(s.delay_s for s in dyn) > 0.035 and max(s.payload_kg for s in dyn) > 2.7
    nominal = SkillStart.nominal()
    assert (nominal.entry_cmd, nominal.friction, nominal.payload_kg, nominal.strength, nominal.delay_s) == \
        ((0.0, 0.0, 0.0), 0.8, 0.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="strength"):
        SkillStart(strength=0.0)
    with pytest.raises(ValueError, match="delay_s must be finite"):
        SkillStart(delay_s=math.nan)


@pytest.mark.integration
def test_dynamics_randomisation_changes_the_model_and_is_restored(rig):
    m, g = rig.model, rig.go2
    ids = g.actuator_ids
    before = {"mass": m.body_mass.copy(), "fric": m.geom_friction.copy(), "force": m.actuator_forcerange.copy(),
              "damp": m.dof_damping.copy(), "bias": m.actuator_biasprm.copy(), "gain": m.actuator_gainprm.copy()}
    start = SkillStart(friction=0.45, payload_kg=2.5, strength=0.85, delay_s=0.03)
    rig.apply_dynamics(start)
    assert m.body_mass[g.base_body_id] == pytest.approx(before["mass"][g.base_body_id] + 2.5)
    assert np.allclose(m.geom_friction[g.foot_geom_ids, 0], 0.45)
    assert np.allclose(m.actuator_forcerange[ids], 0.85 * before["force"][ids])
    k0 = g.back_emf_nms_rad
    # the torque–speed line: stall torque ×0.85, the same no-load speed (k scaled alike), and the
    # joint's passive damping carries the scaled k, so the walking PD law is unchanged inside it
    assert np.allclose(m.dof_damping[g.dof_adr] - before["damp"][g.dof_adr], -0.15 * k0)
    assert np.allclose(m.actuator_biasprm[ids, 2] - before["bias"][ids, 2], -0.15 * k0)
    assert rig._delay_steps == round(0.03 / m.opt.timestep) == 12
    rig.restore_dynamics()
    for key, arr in (("mass", m.body_mass), ("fric", m.geom_friction), ("force", m.actuator_forcerange),
                     ("damp", m.dof_damping), ("bias", m.actuator_biasprm), ("gain", m.actuator_gainprm)):
        assert np.array_equal(arr, before[key]), key
    # a run under those dynamics leaves the model as it found it, and each change matters
    base = rig.run(SkillCommand("jump"), SkillStart.nominal(), after_s=0.3)
    for change in ({"payload_kg": 3.0}, {"friction": 0.4}, {"strength": 0.8}, {"delay_s": 0.04}):
        o = rig.run(SkillCommand("jump"), SkillStart(**change), after_s=0.3)
        assert not np.allclose(o.trace[:, 1:5], base.trace[:, 1:5], atol=1e-4), change
    for key, arr in (("mass", m.body_mass), ("fric", m.geom_friction), ("force", m.actuator_forcerange),
                     ("damp", m.dof_damping), ("bias", m.actuator_biasprm), ("gain", m.actuator_gainprm)):
        assert np.array_equal(arr, before[key]), key
    again = rig.run(SkillCommand("jump"), SkillStart.nominal(), after_s=0.3)
    assert np.allclose(again.trace, base.trace)


def test_a_command_delay_reaches_the_servos_late(rig):
    """With a 40 ms delay the legs start to move two control ticks later than without."""
    def first_move(delay):
        import mujoco

        rig.run(None, SkillStart(walk_s=0.0), after_s=0.02)  # a fresh standing robot
        m, d = rig.model, rig.data
        mujoco.mj_resetData(m, d)
        rig.restore_dynamics()
        rig.apply_dynamics(SkillStart(delay_s=delay))
        rig.go2.reset(d)
        rig.prime_commands()
        rig.player.start(SkillCommand("crouch"), 0.0)
        q0 = rig.go2.joint_pos(d).copy()
        for tick in range(8):
            rig.player.drive(d, tick * 0.02, rig.loco)
            rig._advance()
            if np.abs(rig.go2.joint_pos(d) - q0).max() > 0.02:
                rig.restore_dynamics()
                return tick
        rig.restore_dynamics()
        return None

    t0, t40 = first_move(0.0), first_move(0.04)
    assert t0 is not None and t40 is not None and t40 >= t0 + 2


@pytest.mark.integration
def test_settle_time_is_measured_after_the_skill(standing):
    s = standing["crouch"].settle_s()
    assert s is not None and 0.0 <= s <= 0.6


@pytest.mark.integration
def test_cma_es_search_checkpoints_every_generation_and_resumes(tmp_path):
    """One skill, a tiny search: two generations, then two more from the checkpoint."""
    import json
    from dataclasses import replace

    from aprebot.train.settings import SkillTrainSettings
    from aprebot.train.skills import train_skills

    cfg = replace(SkillTrainSettings.quick(), workers=1, generations=2)
    out, run_dir = tmp_path / "skills.json", tmp_path / "ckpt"
    res = train_skills(run_dir, cfg, skills=("jump",), model_path=out)
    state = json.loads((run_dir / "state.json").read_text())
    assert state["skills"]["jump"]["generation"] == 2 and (run_dir / "cma-jump.pkl").is_file()
    assert set(res["params"]) == {"jump"} and res["held_out"]["jump"]["trials"] == 1
    res2 = train_skills(run_dir, replace(cfg, generations=4), skills=("jump",), model_path=out)
    assert [c["generation"] for c in res2["curves"]["jump"]] == [1, 2, 3, 4]  # resumed, not restarted
    assert res2["curves"]["jump"][:2] == res["curves"]["jump"]


@pytest.mark.slow
def test_train_skills_quick_writes_params_and_card_and_resumes(tmp_path, monkeypatch):
    import json

    from aprebot.cli.main import main

    monkeypatch.chdir(tmp_path)
    out = tmp_path / "skills.json"
    run_dir = tmp_path / "ckpt"
    args = ["train", "skills", "--quick", "--out", str(out), "--run-dir", str(run_dir), "--workers", "1", "--json"]
    assert main(args) == 0
    res = json.loads(out.read_text())
    assert set(res["params"]) == set(SKILLS) and res["command"].startswith("aprebot train skills --quick")
    assert res["optimiser"].startswith("CMA-ES")
    card = out.with_suffix(".md").read_text()
    assert card.startswith("# Evasive skills") and "held out" in card.lower()
    from aprebot.core.model_hash import check_model_hash, file_sha256

    assert check_model_hash(out, required=True) == file_sha256(out)  # skills.md holds the file's hash
    state = json.loads((run_dir / "state.json").read_text())
    assert all(state["skills"][n]["generation"] == 2 for n in SKILLS)
    assert all((run_dir / f"cma-{n}.pkl").is_file() for n in SKILLS)
    assert all(len(res["curves"][n]) == 2 for n in SKILLS)
    # the plans read a parameter file like this one
    plan = plan_skill(SkillCommand("dash", 1.0, 1.0), {**shipped_skill_params(), **res["params"]})
    assert plan.duration_s > 0.3
    # run again: resumed, nothing left to search, the same parameters
    assert main(args) == 0
    assert json.loads(out.read_text())["params"] == res["params"]
