"""Dynamics perturbations of the simulated Go2 (aprebot_sim.world.dynamics, SimRobot ``dynamics=``):
strict parsing of ``--dynamics`` and the config section it sets; each perturbation measured on the
model and data it acts on (a robot–floor contact's friction, the mass and centre of mass, a servo's
torque for a fixed error, a joint command reaching the servos late, a controller's command reaching
the robot whole control ticks late, a sensor sample delivered late with its stamp); the nominal path
untouched, and no cache handing a perturbed model on."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from aprebot.core.frames import VelocityCommand, rig_from_config
from aprebot_sim.actors.obstacles import Human
from aprebot_sim.backend import SimRobot
from aprebot_sim.world.dynamics import (DYNAMICS_KEYS, PAYLOAD_SIZE_M, CommandDelay, DynamicsSpec, DynamicsSpecError,
                                        JointDelay, payload_inertia, perturb_model)
from aprebot_sim.world.go2 import FLOOR_GEOM, Go2, Go2Settings
from aprebot_sim.world.scene import build_world

ALL = "friction=0.4,payload_kg=3,motor_strength=0.8,action_delay_s=0.04,camera_latency_s=0.14,odom_latency_s=0.045"


def walker() -> Human:
    """A person 6 m ahead, walking at the robot from t = 3 s (far away for these short runs)."""
    return Human(id=1, start_xy_m=(6.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0, start_s=3.0,
                 radius_m=0.25, height_m=1.7)


# ------------------------------------------------------------------------------------- parsing

BAD_SPECS = [
    ("bogus=1", ["bogus", "known:", "friction", "odom_latency_s"]),
    ("friction", ["friction", "needs a value", "0 < friction <= 3"]),
    ("payload_kg=", ["payload_kg", "needs a value"]),
    ("payload_kg=1,payload_kg=2", ["payload_kg", "twice"]),
    ("motor_strength=strong", ["motor_strength='strong'", "not a number", "0 < motor_strength <= 2"]),
    ("action_delay_s=nan", ["action_delay_s=nan", "not a finite number"]),
    ("odom_latency_s=inf", ["odom_latency_s=inf", "not a finite number"]),
    ("friction=0", ["friction=0", "out of range", "the model's own"]),
    ("friction=3.5", ["friction=3.5", "0 < friction <= 3"]),
    ("payload_kg=16", ["payload_kg=16", "0 <= payload_kg <= 15"]),
    ("payload_kg=-1", ["payload_kg=-1", "out of range"]),
    ("motor_strength=0", ["motor_strength=0", "0 < motor_strength <= 2"]),
    ("motor_strength=2.5", ["motor_strength=2.5", "out of range"]),
    ("action_delay_s=0.3", ["action_delay_s=0.3", "0 <= action_delay_s <= 0.2"]),
    ("joint_delay_s=0.25", ["joint_delay_s=0.25", "0 <= joint_delay_s <= 0.2"]),
    ("joint_delay_s=-0.01", ["joint_delay_s=-0.01", "out of range"]),
    ("joint_delay_s=fast", ["joint_delay_s='fast'", "not a number"]),
    ("camera_latency_s=1.5", ["camera_latency_s=1.5", "0 <= camera_latency_s <= 1"]),
    ("friction=0.4,,payload_kg=3", ["empty entry"]),
]


@pytest.mark.parametrize("spec,fragments", BAD_SPECS, ids=[s for s, _ in BAD_SPECS])
def test_a_bad_spec_is_one_line_naming_the_key_value_and_range(spec, fragments):
    with pytest.raises(DynamicsSpecError) as err:
        DynamicsSpec.parse(spec)
    message = str(err.value)
    assert "\n" not in message and message.startswith("--dynamics:")
    for f in fragments:
        assert f in message, message


def test_empty_spec_is_none_and_the_text_is_canonical():
    for blank in ("", "  ", "motor_strength=1,payload_kg=0"):
        spec = DynamicsSpec.parse(blank)
        assert not spec and spec.to_text() == "" and spec == DynamicsSpec()
    spec = DynamicsSpec.parse(" odom_latency_s=0.045 , friction=0.40,payload_kg=3 ")
    assert spec.to_text() == "friction=0.4,payload_kg=3,odom_latency_s=0.045"  # field order, %g
    assert DynamicsSpec.parse(spec.to_text()) == spec
    assert spec.slug() == "friction0.4_payload_kg3_odom_latency_s0.045"
    assert DynamicsSpec.parse(ALL).to_text() == ALL
    assert DYNAMICS_KEYS == ("friction", "payload_kg", "motor_strength", "action_delay_s", "joint_delay_s",
                             "camera_latency_s", "odom_latency_s")
    both = DynamicsSpec.parse("joint_delay_s=0.0200,action_delay_s=0.04")
    assert (both.action_delay_s, both.joint_delay_s) == (0.04, 0.02)
    assert both.to_text() == "action_delay_s=0.04,joint_delay_s=0.02" and DynamicsSpec.parse(both.to_text()) == both
    assert DynamicsSpec.parse("action_delay_s=0.02").changed() == {"action_delay_s": 0.02}  # not the joint delay
    with pytest.raises(DynamicsSpecError, match="payload_kg=True is not a number"):
        DynamicsSpec(payload_kg=True)


def test_the_config_declares_the_nominal_values_and_the_spec_sets_keys_over_them(cfg):
    assert DynamicsSpec.from_config(cfg.sim_dynamics) == DynamicsSpec()  # the defaults perturb nothing
    assert DynamicsSpec.effective(cfg, None) == DynamicsSpec()
    over = cfg.with_sets(["sim_dynamics.payload_kg=2", "sim_dynamics.friction=1.2"])
    assert DynamicsSpec.effective(over, None).to_text() == "friction=1.2,payload_kg=2"
    assert DynamicsSpec.effective(over, "payload_kg=3,action_delay_s=0.02").to_text() == \
        "friction=1.2,payload_kg=3,action_delay_s=0.02"
    delays = cfg.with_sets(["sim_dynamics.joint_delay_s=0.01", "sim_dynamics.action_delay_s=0.06"])
    assert DynamicsSpec.effective(delays, "joint_delay_s=0.02").to_text() == "action_delay_s=0.06,joint_delay_s=0.02"
    with pytest.raises(DynamicsSpecError, match=r"^sim_dynamics\.joint_delay_s=0\.5 is out of range"):
        DynamicsSpec.from_config({"joint_delay_s": 0.5})
    with pytest.raises(DynamicsSpecError, match=r"^sim_dynamics\.payload_kg=20 is out of range"):
        DynamicsSpec.from_config({"payload_kg": 20.0})


# ------------------------------------------------------------------------------- on the model


@pytest.fixture(scope="module")
def scene(cfg):
    """(trial, rig): a scene to build models of."""
    from aprebot_sim.scenarios.catalog import RobotStart, Trial

    trial = Trial("test", 0, 5.0, RobotStart(0.0, 0.0, 0.0), [walker()], 1, "front", 0.0, {1: {}})
    return trial, rig_from_config(cfg)


def _model(scene, text: str = ""):
    trial, rig = scene
    model, _ = build_world(trial, rig, go2_params=Go2Settings())
    derived = perturb_model(model, DynamicsSpec.parse(text))
    return model, derived


def _stand(model, ticks: int = 40):
    """A robot reset and held in its standing pose by the servos for ``ticks`` × 20 ms."""
    data = mujoco.MjData(model)
    go2 = Go2(model)
    go2.reset(data)
    mujoco.mj_step(model, data, nstep=8 * ticks)
    return data, go2


def test_every_robot_floor_contact_has_exactly_the_friction_and_the_obstacles_keep_theirs(scene):
    nominal, _ = _model(scene)
    model, _ = _model(scene, "friction=0.4")
    data, go2 = _stand(model)
    floor = model.geom(FLOOR_GEOM).id
    robot = np.array(sorted(go2.robot_geom_ids))
    d0, _ = _stand(nominal)  # the same standing physics: friction does not move a robot standing still

    def floor_contacts(d):
        return {tuple(sorted(d.contact[i].geom)): d.contact[i] for i in range(d.ncon) if floor in d.contact[i].geom}

    contacts, before = floor_contacts(data), floor_contacts(d0)
    assert contacts.keys() == before.keys() and len(contacts) >= 4  # four feet, and calves, on the floor
    assert {round(float(c.friction[0]), 6) for c in before.values()} == {0.786, 1.0}  # the model's own: feet, calves
    for pair, c in contacts.items():
        assert c.friction[0] == c.friction[1] == 0.4  # sliding, both tangent directions
        np.testing.assert_array_equal(c.friction[2:], before[pair].friction[2:])  # torsional, rolling: unchanged
        assert c.dim == before[pair].dim
    # every other robot primitive meets the floor at F too (max(min(own, F), F)); obstacles keep theirs
    prim = [g for g in robot if model.geom_contype[g] and model.geom_priority[g] == model.geom_priority[floor]]
    assert prim and np.all(np.maximum(model.geom_friction[prim, 0], model.geom_friction[floor, 0]) == 0.4)
    obstacle = [g for g in range(model.ngeom) if model.geom(g).name.startswith("obstacle_")]
    np.testing.assert_array_equal(model.geom_friction[obstacle], nominal.geom_friction[obstacle])
    assert np.all(np.maximum(model.geom_friction[prim, 0], model.geom_friction[obstacle[0], 0])
                  == np.maximum(nominal.geom_friction[prim, 0], nominal.geom_friction[obstacle[0], 0]))


def test_a_payload_adds_its_mass_on_top_of_the_trunk_with_its_inertia(scene):
    nominal, _ = _model(scene)
    model, derived = _model(scene, "payload_kg=3")
    b = Go2(model).base_body_id
    m0, c0 = float(nominal.body_mass[b]), nominal.body_ipos[b]
    assert model.body_mass[b] == pytest.approx(m0 + 3.0)
    assert model.body_subtreemass[0] == pytest.approx(nominal.body_subtreemass[0] + 3.0)  # mj_setConst ran
    p = np.array(derived["payload_com_m"])
    assert p[2] > 0.08 and p[:2].tolist() == [0.0, 0.0]  # above the trunk's top, centred
    np.testing.assert_allclose(model.body_ipos[b], (m0 * c0 + 3.0 * p) / (m0 + 3.0), atol=1e-5)
    # the inertia about the new centre, by the parallel-axis theorem, in the body frame
    def tensor(m):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[b])
        R = R.reshape(3, 3)
        return R @ np.diag(m.body_inertia[b]) @ R.T

    def shift(mass, d):
        return mass * (d @ d * np.eye(3) - np.outer(d, d))

    c = model.body_ipos[b]
    expected = tensor(nominal) + shift(m0, c0 - c) + np.diag(payload_inertia(3.0, PAYLOAD_SIZE_M)) + shift(3.0, p - c)
    np.testing.assert_allclose(tensor(model), expected, atol=2e-5)  # payload_com_m is rounded to 10 µm
    # the whole robot's centre of mass, as MuJoCo computes it, moved toward the payload
    d0, d1 = mujoco.MjData(nominal), mujoco.MjData(model)
    for m, d in ((nominal, d0), (model, d1)):
        Go2(m).reset(d)
    np.testing.assert_allclose(d1.xpos[b], d0.xpos[b])  # the same pose (the payload has no geometry)
    m_robot = nominal.body_subtreemass[b]
    top = d1.xpos[b] + d1.xmat[b].reshape(3, 3) @ p
    np.testing.assert_allclose(d1.subtree_com[b], (m_robot * d0.subtree_com[b] + 3.0 * top) / (m_robot + 3.0),
                               atol=1e-5)


def _servo_torque(model, error_rad: float) -> np.ndarray:
    """Each motor's torque (N·m) at rest with its target ``error_rad`` from the joint angle."""
    data = mujoco.MjData(model)
    go2 = Go2(model)
    go2.reset(data)
    q = go2.joint_pos(data).copy()
    go2.set_joint_targets(data, q + error_rad)
    data.act[go2.act_adr] = q + error_rad  # the lag settled on the target
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    return go2.joint_torque(data).copy()


def test_motor_strength_scales_every_motor_torque_and_its_limit(scene):
    nominal, _ = _model(scene)
    model, _ = _model(scene, "motor_strength=0.8")
    np.testing.assert_allclose(_servo_torque(model, 0.05), 0.8 * _servo_torque(nominal, 0.05), rtol=1e-9)
    big = _servo_torque(nominal, 3.0)  # saturated: the stall torque
    np.testing.assert_allclose(np.abs(big), Go2(nominal).torque_limit_nm)
    np.testing.assert_allclose(_servo_torque(model, 3.0), 0.8 * big, rtol=1e-9)
    # the back-EMF line keeps its no-load speed: k scaled with the stall torque
    np.testing.assert_allclose(Go2(model).back_emf_nms_rad, 0.8 * Go2(nominal).back_emf_nms_rad)


def test_a_skill_s_gains_are_scaled_by_the_strength_too(scene):
    from aprebot.robot.skill_tables import SkillCommand
    from aprebot_sim.world.skill_player import SkillPlayer

    gains = {}
    for s in (1.0, 0.8):
        model, _ = _model(scene, "" if s == 1.0 else f"motor_strength={s}")
        player = SkillPlayer(model, Go2(model), strength=s)
        assert player.start(SkillCommand("crouch"), 0.0)
        player.update(mujoco.MjData(model), 0.05)
        gains[s] = (player.servo_command()[0].copy(), model.actuator_gainprm[Go2(model).actuator_ids, 0].copy())
    np.testing.assert_allclose(gains[0.8][0], 0.8 * gains[1.0][0])
    np.testing.assert_allclose(gains[0.8][1], 0.8 * gains[1.0][1])


def test_no_perturbation_leaves_the_model_alone_and_the_cache_stays_nominal(scene):
    a, derived = _model(scene)
    assert derived == {}
    _model(scene, ALL)  # a perturbed copy: the cache keeps the nominal model
    b, _ = _model(scene)
    for name in ("geom_friction", "body_mass", "body_ipos", "body_inertia", "actuator_gainprm", "actuator_biasprm",
                 "actuator_forcerange", "dof_damping", "body_subtreemass"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# -------------------------------------------------------------------------- the delay line


def test_the_joint_delay_hands_each_command_on_whole_physics_steps_late(scene):
    model, _ = _model(scene)
    data = mujoco.MjData(model)
    go2 = Go2(model)
    go2.reset(data)
    line = JointDelay(model, go2, 0.04, 8)
    assert line.steps == 16 and line.delay_s == pytest.approx(0.04)
    line.prime(data)
    start = data.ctrl[go2.actuator_ids].copy()
    seen = []
    for tick in range(6):
        go2.set_joint_targets(data, np.full(12, float(tick)))
        line.push(data)
        for j in range(8):
            line.apply(data, j)
            seen.append(data.ctrl[go2.actuator_ids].copy())
    for step, ctrl in enumerate(seen):  # the command of tick k drives the steps from 8k + 16 on
        k = (step - 16) // 8
        np.testing.assert_array_equal(ctrl, start if k < 0 else np.full(12, float(k)))


def test_the_command_delay_hands_every_command_on_at_the_first_tick_at_or_after_send_plus_d():
    t = [round(0.02 * k, 10) for k in range(8)]
    line = CommandDelay(0.04, 0.02)
    assert line.ticks == 2 and line.delay_s == pytest.approx(0.04)
    line.push(t[1], "a")
    line.push(t[1], "b")  # two sent between the same ticks: both arrive, in order
    line.push(t[2], "c")
    got = {k: line.due(0.02 * k) for k in range(8)}  # the clock as a running float sum would be close to t
    assert got == {0: [], 1: [], 2: [], 3: ["a", "b"], 4: ["c"], 5: [], 6: [], 7: []} and len(line) == 0
    odd = CommandDelay(0.03, 0.02)  # not a multiple of the control period: the next tick after send + D
    assert odd.ticks == 2 and odd.delay_s == pytest.approx(0.04)
    odd.push(0.0, "x")
    assert odd.due(0.02) == [] and odd.due(0.04) == ["x"]
    line.push(0.1, "y")
    state = line.state()
    line.clear()
    assert len(line) == 0 and line.due(1.0) == []
    line.restore(state)
    assert line.due(0.14) == ["y"]


# ---------------------------------------------------------------------------- on the SimRobot


def _ticks(robot: SimRobot, n: int, command=VelocityCommand()) -> list:
    out = []
    for _ in range(n):
        robot.send(command)
        robot.wait_tick()
        d = robot.world.data
        out.append((d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), robot.odometry()))
    return out


@pytest.mark.integration
def test_no_perturbation_is_the_nominal_robot_bit_for_bit(cfg, make_trial):
    runs = []
    for dyn in (None, "", "payload_kg=0,motor_strength=1,action_delay_s=0,joint_delay_s=0"):
        with SimRobot(make_trial(walker()), cfg, dynamics=dyn) as robot:
            assert robot.dynamics_record() == {} and robot.world.joint_delay is None and robot.command_delay is None
            runs.append(_ticks(robot, 25, VelocityCommand(0.5, 0.0, 0.0)))
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            for x, y in zip(a[:3], b[:3]):
                np.testing.assert_array_equal(x, y)
            assert a[3].t_s == b[3].t_s and np.array_equal(a[3].p, b[3].p)


@pytest.mark.integration
def test_the_joint_targets_reach_the_servos_joint_delay_late(cfg, make_trial):
    """An outside controller steps one joint's target at tick K: the servos see it 40 ms later
    with a joint delay (with its gains scaled by the strength), and at once without one — and
    with a command (action) delay, which is the controller's command path, not the servos'."""
    arrival = {}
    for dyn in ("motor_strength=0.8", "motor_strength=0.8,joint_delay_s=0.04",
                "motor_strength=0.8,action_delay_s=0.04"):
        with SimRobot(make_trial(walker()), cfg, dynamics=dyn) as robot:
            g, seen = robot.go2, []
            robot.world.substep_hook = lambda d, t: seen.append((t, d.ctrl[g.actuator_ids[1]],
                                                                 robot.model.actuator_gainprm[g.actuator_ids[1], 0]))
            q = g.joint_pos(robot.world.data).copy()
            for k in range(8):
                target = q + (0.3 if k >= 2 else 0.0)
                robot.set_joint_command(target, np.full(12, 30.0), np.full(12, 1.0))
                robot.wait_tick()
            t_step = 2 * 0.02  # tick 2 starts here
            first = next(t for t, c, _ in seen if c == pytest.approx(q[1] + 0.3))
            arrival[dyn] = first - t_step
            assert all(gain == pytest.approx(0.8 * 30.0) for t, c, gain in seen if t > first)
    assert arrival["motor_strength=0.8"] == pytest.approx(0.0025)  # the first substep of the tick
    assert arrival["motor_strength=0.8,joint_delay_s=0.04"] == pytest.approx(0.0425)  # the one from +40 ms
    assert arrival["motor_strength=0.8,action_delay_s=0.04"] == pytest.approx(0.0025)  # not delayed by it


@pytest.mark.integration
def test_odometry_arrives_odom_latency_late_with_its_stamp(cfg, make_trial):
    quiet = cfg.with_sets(["sim.odom_pos_noise_m=0", "sim.odom_vel_noise_m_s=0", "sim.odom_yaw_noise_rad=0"])
    with SimRobot(make_trial(walker()), quiet, dynamics="odom_latency_s=0.045") as robot:
        truth, hook = {}, robot.world.substep_hook
        robot.world.substep_hook = lambda d, t: (truth.__setitem__(round(t, 6), robot.go2.base_position(d)), hook(d, t))
        ticks = []
        for _ in range(12):
            robot.send(VelocityCommand(0.6, 0.0, 0.0))
            robot.wait_tick()
            ticks.append((robot.now_s(), robot.odometry()))
    for t, odom in ticks:
        if t < 0.06 - 1e-9:  # none due yet (the first, of 0.015 s, is due at 0.06 s): the start's stands
            assert odom.t_s == 0.0
            continue
        assert odom.t_s == pytest.approx(t - 0.045, abs=1e-9)  # exactly L old, with its own stamp
        np.testing.assert_allclose(odom.p, truth[round(odom.t_s, 6)], atol=1e-12)  # the state at its stamp


class _StubCamera:
    """A camera that captures a frame (its stamp) every third tick."""

    def __init__(self):
        self.k = 0

    def update(self, data, t_s):
        self.k += 1
        return ("frame", round(t_s, 6)) if self.k % 3 == 0 else None

    def close(self):
        pass


@pytest.mark.integration
def test_camera_frames_arrive_camera_latency_late_with_their_capture_stamp(cfg, make_trial):
    got = {}
    for dyn in (None, "camera_latency_s=0.14"):
        with SimRobot(make_trial(walker()), cfg, dynamics=dyn) as robot:
            robot._camera = _StubCamera()  # the delivery path, no rendering
            got[dyn] = []
            for _ in range(30):
                robot.send(VelocityCommand())
                robot.wait_tick()
                frame = robot.rgbd()
                if frame is not None:
                    got[dyn].append((round(robot.now_s(), 6), frame[1]))
    assert all(t == stamp for t, stamp in got[None]) and len(got[None]) == 10
    late = got["camera_latency_s=0.14"]
    assert late and all(t == pytest.approx(stamp + 0.14) for t, stamp in late)
    assert [s for _, s in late] == [s for _, s in got[None]][:len(late)]  # the same frames, in order


@pytest.mark.integration
def test_the_perturbed_robot_records_what_it_runs_with(cfg, make_trial):
    with SimRobot(make_trial(walker()), cfg, dynamics=ALL) as robot:
        rec = robot.dynamics_record()
    assert rec["dynamics"] == ALL
    assert rec["dynamics_values"] == DynamicsSpec.parse(ALL).values()
    assert rec["dynamics_model"]["action_delay_s"] == 0.04 and rec["dynamics_model"]["base_mass_kg"] > 9
    assert "joint_delay_s" not in rec["dynamics_model"]  # ALL delays the commands, not the servos
    with SimRobot(make_trial(walker()), cfg, dynamics="action_delay_s=0.03,joint_delay_s=0.011") as robot:
        rec = robot.dynamics_record()
    # as realised: the command delay in whole 20 ms ticks, the joint delay in whole 2.5 ms steps
    assert rec["dynamics_model"] == {"action_delay_s": 0.04, "joint_delay_s": 0.01}
    assert rec["dynamics_values"]["action_delay_s"] == 0.03 and rec["dynamics_values"]["joint_delay_s"] == 0.011


@pytest.mark.integration
def test_trial_json_and_the_metrics_record_the_perturbation_only_when_there_is_one(cfg, make_trial, tmp_path):
    import json

    from aprebot.eval.missions.trial import TrialOptions, run_trial

    outs = {}
    for dyn in (None, "payload_kg=3,odom_latency_s=0.045"):
        out = tmp_path / str(bool(dyn))
        metrics = run_trial(make_trial(walker(), duration_s=0.6), cfg,
                            TrialOptions(tree="trees/aprebot.yaml", perception="privileged", dynamics=dyn,
                                         out_dir=str(out), plot=False))
        outs[dyn] = (metrics, json.loads((out / "trial.json").read_text()))
    metrics, trial = outs[None]
    assert not any(k.startswith("dynamics") for k in (*metrics, *trial))
    metrics, trial = outs["payload_kg=3,odom_latency_s=0.045"]
    for rec in (metrics, trial):
        assert rec["dynamics"] == "payload_kg=3,odom_latency_s=0.045"
        assert rec["dynamics_values"] == {**DynamicsSpec().values(), "payload_kg": 3.0, "odom_latency_s": 0.045}
        assert rec["dynamics_model"]["base_mass_kg"] == pytest.approx(6.514 + 3.0, abs=1e-3)  # the fitted trunk's + 3


@pytest.mark.integration
def test_an_oracle_snapshot_of_the_joint_delayed_robot_holds_the_commands_in_flight(cfg, make_trial):
    from aprebot_sim.oracle.feasibility import Snapshot

    with SimRobot(make_trial(walker()), cfg, dynamics="joint_delay_s=0.04") as robot:
        _ticks(robot, 10, VelocityCommand(0.5, 0.0, 0.0))
        snap = Snapshot.capture(robot)
        first = _ticks(robot, 10, VelocityCommand(0.5, 0.0, 0.0))
        snap.restore(robot)
        again = _ticks(robot, 10, VelocityCommand(0.5, 0.0, 0.0))
    for a, b in zip(first, again):  # the restored run repeats the original to the bit
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[2], b[2])


# ------------------------------------------------------------ the command (action) delay


def _first_tick(dyn, cfg, make_trial, k_send: int = 3, n: int = 8):
    """Send zero until tick ``k_send``, then 0.5 m/s: the first tick the walking policy runs on
    0.5 m/s, and the watchdog's last feed after each tick."""
    with SimRobot(make_trial(walker()), cfg, dynamics=dyn) as robot:
        first, fed = None, []
        for k in range(n):
            robot.send(VelocityCommand(0.5 if k >= k_send else 0.0, 0.0, 0.0))
            robot.wait_tick()  # tick k ran on robot.loco.command
            fed.append(robot.watchdog.last_s)
            if first is None and robot.loco.command[0] == 0.5:
                first = k
        return first, fed


def _watchdog_stop(dyn, cfg, make_trial) -> float:
    """Send 0.5 m/s for 5 ticks, then nothing: when (s) the watchdog stops the walking command."""
    with SimRobot(make_trial(walker()), cfg, dynamics=dyn) as robot:
        for _ in range(5):
            robot.send(VelocityCommand(0.5, 0.0, 0.0))
            robot.wait_tick()
        while robot.loco.command[0] == 0.5:
            t = robot.now_s()
            robot.wait_tick()
        assert robot.watchdog.trips == 1
        return t


@pytest.mark.integration
def test_a_command_sent_at_tick_k_takes_effect_d_later_and_feeds_the_watchdog_on_arrival(cfg, make_trial):
    t = [0.02 * k for k in range(8)]
    first, fed = _first_tick(None, cfg, make_trial)
    assert first == 3 and fed == pytest.approx(t)  # nominal: the tick it is sent
    first, fed = _first_tick("action_delay_s=0.02", cfg, make_trial)
    assert first == 4  # the next tick
    assert fed[0] is None and fed[1:] == pytest.approx(t[1:])  # fed when the first arrives, a tick after sending
    first, fed = _first_tick("action_delay_s=0.04", cfg, make_trial)
    assert first == 5  # two ticks later
    assert fed[:2] == [None, None] and fed[2:] == pytest.approx(t[2:])
    # the last command sent at 0.08 s arrives at 0.12 s: the watchdog times out 2 ticks later too
    timeout = cfg.robot.command_timeout_s
    nominal = _watchdog_stop(None, cfg, make_trial)
    assert nominal - 0.08 > timeout >= nominal - 0.02 - 0.08  # the first tick past the timeout
    assert _watchdog_stop("action_delay_s=0.04", cfg, make_trial) == pytest.approx(nominal + 0.04, abs=1e-6)


@pytest.mark.integration
def test_every_command_arrives_in_order_none_lost_and_a_skill_starts_on_arrival(cfg, make_trial):
    """Three commands sent between two ticks all reach the robot, in order, at the tick D after
    they were sent; the first skill request starts its skill then, the second arrives while it
    runs and is refused as without a delay."""
    from aprebot.robot.skill_tables import SkillCommand

    for dyn, late in ((None, 0), ("action_delay_s=0.02", 1), ("action_delay_s=0.04", 2)):
        with SimRobot(make_trial(walker()), cfg, dynamics=dyn) as robot:
            seen, set_command = [], robot.loco.set_command
            robot.loco.set_command = lambda vx, vy, w: (seen.append((round(robot.now_s(), 6), vx)),
                                                        set_command(vx, vy, w))
            for _ in range(2):
                robot.send(VelocityCommand())
                robot.wait_tick()
            t_send = robot.now_s()
            robot.send(VelocityCommand(0.1, 0.0, 0.0))
            robot.send(VelocityCommand(0.2, 0.0, 0.0, SkillCommand("crouch")))
            robot.send(VelocityCommand(0.3, 0.0, 0.0, SkillCommand("crouch")))
            for _ in range(4):
                robot.wait_tick()
            t_arrive = round(t_send + 0.02 * late, 6)
            assert [v for t, v in seen if t == t_arrive] == [0.1, 0.2, 0.3]  # all three, in order, then
            assert all(t < t_arrive for t, v in seen if v == 0.0)
            assert robot.skills_started == 1 and robot.skills_refused == 1
            assert robot.skills.t0_s == pytest.approx(t_send + 0.02 * late)  # the skill started on arrival
            assert robot.skill_log == [(pytest.approx(t_send + 0.02 * late), SkillCommand("crouch"))]
            assert robot.skill_state().active and robot.skill_state().name == "crouch"


@pytest.mark.integration
def test_an_oracle_snapshot_carries_the_commands_in_flight_and_a_rollout_drops_them(cfg, make_trial):
    from aprebot_sim.oracle.feasibility import Snapshot, rollout
    from aprebot_sim.oracle.primitives import Primitive

    with SimRobot(make_trial(walker()), cfg, dynamics="action_delay_s=0.04") as robot:
        for k in range(10):
            robot.send(VelocityCommand(0.05 * k, 0.0, 0.0))
            robot.wait_tick()
        robot.send(VelocityCommand(0.6, 0.0, 0.0))  # in flight with the previous two ticks'
        snap = Snapshot.capture(robot)
        assert [c.vx for _, c in snap.commands] == pytest.approx([0.4, 0.45, 0.6])

        def run():
            out = []
            for _ in range(6):
                robot.wait_tick()
                out.append((robot.world.data.qpos.copy(), robot.loco.command.copy()))
            return out

        first = run()
        assert [c[0] for _, c in first[:4]] == pytest.approx([0.4, 0.45, 0.6, 0.6])  # each 2 ticks after sending
        snap.restore(robot)
        again = run()
        for a, b in zip(first, again):  # the restored run repeats the original to the bit
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
        rollout(robot, snap, Primitive("stand", "stand"), robot.primary_index, snap.t_s + 0.1, snap.t_s + 0.1)
        assert len(robot.command_delay) == 0 and robot.loco.command.tolist() == [0.0, 0.0, 0.0]


@pytest.mark.integration
def test_the_oracle_s_fork_tap_records_a_delayed_skill_when_it_started(cfg, make_trial):
    """With a command delay a skill starts after the tick that asked for it (the mission's
    ``started`` never says so): the tap takes it from the robot's own record, at its start."""
    from types import SimpleNamespace

    from aprebot.robot.skill_tables import SkillCommand
    from aprebot_sim.oracle.feasibility import ForkTap

    trial = make_trial(walker())
    with SimRobot(trial, cfg, dynamics="action_delay_s=0.04") as robot:
        tap = ForkTap(robot, trial, (0.0,))
        for k in range(5):
            command = VelocityCommand(0.0, 0.0, 0.0, SkillCommand("crouch", direction=-1.0) if k == 1 else None)
            before = robot.skill_state().active
            robot.send(command)
            tap.on_mission_tick(SimpleNamespace(t_s=robot.now_s(), started=None, command=command, skill_before=before))
            robot.wait_tick()
        assert tap.error is None
        assert tap.skills == [(pytest.approx(0.02 + 0.04), "crouch", -1.0, 1.0)]
