"""Property-based tests (hypothesis) of the Go2 bridge's safety path: arbitrary message sequences
(NaN, inf and huge values, stale, future, repeated and out-of-order stamps, frame jumps, e-stop
toggles, arbitrary commands and skills, a walking policy returning garbage) fed to the gate, the
odometry selector and the whole bridge (the DDS-free harness of tests/test_go2_gate.py), and the
invariants checked after every step:

- sport mode: every ``Move`` is finite, inside the speed envelope, sent without the e-stop or a
  fault, from a finite, fresh pose, and satisfies the geofence at that pose;
- low level: every ``rt/lowcmd`` write is finite, inside the joint range and the gain limits,
  with the implied torque within the motors' limits at the newest state; only damping (kp 0)
  while the e-stop is engaged; nothing before the stand-up was allowed; the walking policy only
  ever sees finite commands inside the envelope; a skill starts only from a fresh pose with its
  known displacement inside the fence;
- the odometry selector only ever returns finite poses with unit quaternions whose stamps never
  run back.

The default run tries a few thousand inputs in total (derandomized: the same ones every run); the
``slow`` versions try many more from fixed seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from aprebot.config import load_config
from aprebot.core.frames import Odometry, VelocityCommand
from aprebot.core.skills import SKILLS, SkillCommand
from aprebot.robot.envelope import SpeedEnvelope
from aprebot.robot.go2.gate import (JOINT_LIMITS_RAD, KD_MAX_NMS_RAD, KP_MAX_NM_RAD, MOTOR_TORQUE_LIMIT_NM,
                                    REMOTE_STOP_KEYS, SKILL_DRIFT_M, SafetyGate, odometry_problem)
from aprebot.robot.go2.odometry import OdometrySelector
from aprebot.robot.go2.safety import Geofence
from test_go2_gate import harness, harness_config, lowstate_msg, lio_msg, sport_msg

BAD = [math.nan, math.inf, -math.inf, 1e12, -1e12]


def mostly(good, bad, n_good: int = 6):
    """``good`` about n_good times in n_good + 1, else one of ``bad``."""
    return st.one_of(*([good] * n_good), st.sampled_from(bad))


step_m = st.floats(-0.03, 0.03)
speed = mostly(st.floats(-3.0, 3.0), BAD + [0.0])
#: a message's stamp relative to the clock: on time, late, stale, in the future, or "repeat the last"
stamp_offset = st.sampled_from([0.0] * 8 + [-0.01, -0.3, -2.0, 0.4, 5.0, None])
#: a corrupted field of a message (mostly none): position, quaternion (value or norm), velocity, gyro
corrupt = st.one_of(*([st.none()] * 5), st.tuples(st.sampled_from(["p", "q", "qnorm", "v", "gyro"]),
                                                  st.sampled_from(BAD + [1.3, 0.0])))
advance = st.sampled_from([0.0, 0.02, 0.02, 0.02, 0.1, 0.6, 3.0])
MESSAGE = (st.tuples(step_m, step_m, st.floats(-0.01, 0.01)), st.floats(-0.05, 0.05),
           st.tuples(st.floats(-1.5, 1.5), st.floats(-1.0, 1.0), st.floats(-0.2, 0.2)), corrupt, stamp_offset)

SPORT_EVENT = st.one_of(
    st.tuples(st.just("sport"), *MESSAGE),
    st.tuples(st.just("sport"), *MESSAGE),
    st.tuples(st.just("lio"), *MESSAGE),
    st.tuples(st.just("cmd"), speed, speed, speed),
    st.tuples(st.just("cmd"), speed, speed, speed),
    st.tuples(st.just("advance"), advance),
    st.tuples(st.just("jump"), st.sampled_from(["sport", "lio"]), st.floats(-20, 20), st.floats(-3.2, 3.2)),
    st.tuples(st.just("estop"), st.booleans()),
    st.tuples(st.just("drive"), st.sampled_from([5, 15, 30]), st.floats(-1.5, 1.5), st.floats(-1.0, 1.0),
              st.floats(-2.0, 2.0)),
)


def _quat(yaw: float, scale: float = 1.0):
    return (scale * math.cos(yaw / 2), 0.0, 0.0, scale * math.sin(yaw / 2))


class World:
    """The true base (m, rad) and what each source reports it as (its own frame)."""

    def __init__(self):
        self.p = np.array([0.0, 0.0, 0.3])
        self.yaw = 0.0
        self.frames = {"sport": (np.zeros(3), 0.0), "lio": (np.array([2.0, -1.0, 0.0]), 0.5)}
        self.last_stamp = {"sport": 0.0, "lio": 0.0}

    def message(self, source, clock, dp, dyaw, v, bad=None, offset=0.0):
        """The message of ``source`` after the base moved by ``dp`` (m) and ``dyaw`` (rad), in the
        source's frame, with the field ``bad[0]`` corrupted to ``bad[1]`` (None: none)."""
        self.p = self.p + np.asarray(dp, dtype=float)
        self.yaw = self.yaw + dyaw
        t, yaw_off = self.frames[source]
        c, s = math.cos(yaw_off), math.sin(yaw_off)
        p = np.array([c * self.p[0] - s * self.p[1], s * self.p[0] + c * self.p[1], self.p[2]]) + t
        q, vv, gyro = np.array(_quat(self.yaw + yaw_off)), np.asarray(v, dtype=float), np.array([0.0, 0.0, dyaw])
        if bad is not None:
            field, value = bad
            if field == "qnorm":
                with np.errstate(invalid="ignore", over="ignore"):
                    q = q * value
            else:
                {"p": p, "q": q, "v": vv, "gyro": gyro}[field][0] = value
        stamp = self.last_stamp[source] if offset is None else max(0.0, clock + 100.0 + offset)
        self.last_stamp[source] = stamp
        if source == "sport":
            return sport_msg(stamp, p=tuple(p), q=tuple(q), v=tuple(vv), gyro=tuple(gyro))
        return lio_msg(stamp, p=tuple(p), q=tuple(q), v=tuple(vv), w=tuple(gyro))


def _fence_ok(fence: Geofence, odom: Odometry, v) -> bool:
    yaw = odom.yaw
    vw = np.array([math.cos(yaw) * v[0] - math.sin(yaw) * v[1], math.sin(yaw) * v[0] + math.cos(yaw) * v[1]])
    d, n = fence.inside_distance(odom.p[:2])
    out = float(vw @ n)
    if d > 0:
        return out <= d / fence.lookahead_s + 1e-6
    return out <= 1e-6 and float(np.linalg.norm(vw - out * n)) <= 1e-6


def _pose_ok(robot, now) -> bool:
    cur = robot.odom_select.current()
    if cur is None:
        return False
    pose, arrival = cur
    return (odometry_problem(pose) is None and abs(now - pose.t_s) <= robot._stale_s + 1e-9
            and now - arrival <= robot._stale_s + 1e-9)


def _drive(robot, world, n, vx, vy, wz, step):
    """``n`` control ticks of good messages from both sources (the base moving with the command)
    and the command ``(vx, vy, wz)``: a stretch in which the robot moves."""
    for _ in range(n):
        yaw = world.yaw
        dp = 0.02 * np.array([math.cos(yaw) * vx - math.sin(yaw) * vy, math.sin(yaw) * vx + math.cos(yaw) * vy, 0.0])
        v = (float(dp[0] / 0.02), float(dp[1] / 0.02), 0.0)
        robot._on_message("sport", world.message("sport", robot.clock, dp, 0.02 * wz, v))
        robot._on_message("lio", world.message("lio", robot.clock, (0.0, 0.0, 0.0), 0.0, v))
        try:
            robot.send(VelocityCommand(vx, vy, wz))
        except Exception:
            assert robot.fault is not None
        step()


def check_sport_sequence(config, events) -> dict:
    """Run ``events`` on a sport-mode harness bridge; assert the invariants after every step."""
    robot = harness(config=config)
    world = World()
    env: SpeedEnvelope = robot.envelope
    seen = {"moves": 0, "stops": 0, "rejected": 0}
    robot.clock = 0.0

    def step():
        before = len(robot._sport.calls)
        estop, fault = robot.estop_state.engaged, robot.fault
        robot.clock += 0.02
        robot.tick()
        for call in robot._sport.calls[before:]:
            if call[0] != "Move":
                seen["stops"] += 1
                continue
            seen["moves"] += 1
            v = np.array(call[1:])
            assert np.all(np.isfinite(v)), call
            assert env.contains(v, tol=1e-6), call
            assert not estop and fault is None and robot.fault is None, call
            assert _pose_ok(robot, robot.clock), (call, robot.odom_select.current())
            assert robot.geofence is not None and _fence_ok(robot.geofence, robot.odometry(), v), call

    for ev in events:
        kind = ev[0]
        if kind == "drive":
            _drive(robot, world, *ev[1:], step)
            continue
        if kind in ("sport", "lio"):
            robot._on_message(kind, world.message(kind, robot.clock, *ev[1:]))
        elif kind == "cmd":
            try:
                robot.send(VelocityCommand(*ev[1:]))
            except Exception as exc:  # only a fault may refuse a command
                assert robot.fault is not None and "fault" in str(exc)
        elif kind == "advance":
            robot.clock += ev[1]
        elif kind == "jump":
            t, yaw = world.frames[ev[1]]
            world.frames[ev[1]] = (t + np.array([ev[2], ev[2] / 2, 0.0]), yaw + ev[3])
        elif kind == "estop":
            robot.estop("test") if ev[1] else robot.release_estop()
        step()
    seen["rejected"] = robot.stats()["gate_rejected"]
    return seen


LOW_EVENT = st.one_of(
    SPORT_EVENT,
    st.tuples(st.just("low"), mostly(st.floats(-5.0, 5.0), BAD), st.sampled_from([1.0] * 4 + [1.3, 0.0, math.nan]),
              st.sampled_from([30, 40, 40, 95]), st.sampled_from([0, 0, 0, 0x10]),
              st.sampled_from([0, 0, 0, REMOTE_STOP_KEYS, 0x20])),
    st.tuples(st.just("skill"), st.sampled_from(SKILLS), st.floats(-1, 1), st.floats(0, 1)),
    st.tuples(st.just("policy"), st.sampled_from([0.0, 0.05, -0.3, 2.0, 50.0, math.nan, math.inf])),
    st.tuples(st.just("walk"), st.sampled_from([5, 15, 30, 60])),
    st.tuples(st.just("walk"), st.sampled_from([5, 15, 30, 60])),
)


def check_lowlevel_sequence(config, events) -> dict:
    """Run ``events`` on a low-level harness bridge; assert the invariants after every step."""
    robot = harness(config=config)
    low = robot._low
    world = World()
    q_meas = np.array([0.0, 0.8, -1.5] * 4)  # the stand pose, measured
    seen = {"writes": 0, "skills": 0, "stiff": 0}
    robot.clock = 0.0

    def lowstate(dq_scale=0.0, scale=1.0, temperature=40, error=0, keys=0):
        dq = np.full(12, dq_scale)
        low._on_lowstate(lowstate_msg(q=q_meas, dq=dq, quat=_quat(0.0, scale), temperature=temperature, error=error,
                                      keys=keys))

    def step():
        estop_at_tick = robot.estop_state.engaged
        before = len(low._pub.writes)
        n_cmds = len(low.policy.commands)
        robot.clock += 0.02
        robot.tick()
        st_now = low.state()
        for q, kp, kd in low._pub.writes[before:]:
            seen["writes"] += 1
            assert np.all(np.isfinite(q)) and np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))
            assert np.all(q >= JOINT_LIMITS_RAD[:, 0] - 1e-9) and np.all(q <= JOINT_LIMITS_RAD[:, 1] + 1e-9)
            assert np.all((kp >= 0) & (kp <= KP_MAX_NM_RAD)) and np.all((kd >= 0) & (kd <= KD_MAX_NMS_RAD))
            assert st_now is not None  # nothing is written before a measurement
            tau = kp * (q - st_now[1]) - kd * st_now[2]
            if kp.max() > 0:
                seen["stiff"] += 1
                tau_ok = np.abs(tau) <= MOTOR_TORQUE_LIMIT_NM * (1 + 1e-9) + 1e-9
                assert np.all(tau_ok), tau
                assert not estop_at_tick, "a stiff write under the e-stop"
        for c in low.policy.commands[n_cmds:]:
            assert np.all(np.isfinite(c)) and robot.envelope.contains(c, tol=1e-6), c

    for ev in events:
        kind = ev[0]
        if kind in ("sport", "lio"):
            robot._on_message(kind, world.message(kind, robot.clock, *ev[1:]))
        elif kind == "cmd":
            try:
                robot.send(VelocityCommand(*ev[1:]))
            except Exception:
                assert robot.fault is not None
        elif kind == "advance":
            robot.clock += ev[1]
        elif kind == "jump":
            t, yaw = world.frames[ev[1]]
            world.frames[ev[1]] = (t + np.array([ev[2], ev[2] / 2, 0.0]), yaw + ev[3])
        elif kind == "estop":
            robot.estop("test") if ev[1] else robot.release_estop()
        elif kind == "low":
            dq, scale, temperature, error, keys = ev[1:]
            lowstate(dq, scale, temperature, error, keys)
        elif kind == "skill":
            start_pose = robot.odom_select.current()
            active = robot.skill_state().active
            try:
                robot.send(VelocityCommand(skill=SkillCommand(ev[1], ev[2], ev[3])))
            except Exception:
                assert robot.fault is not None
            if robot.skill_state().active and not active:  # started here: the gate's conditions held
                seen["skills"] += 1
                pose, arrival = start_pose
                assert _pose_ok(robot, robot.clock) and robot.geofence is not None
                plan = low._skill[0]
                path = robot.gate.skill_path_xy(plan.command, pose, plan.duration_s)
                clear = min(robot.geofence.inside_distance(p)[0] for p in path)
                assert clear >= robot.gate.robot_radius_m + SKILL_DRIFT_M - 1e-9
                assert low.motors() is not None and low.motors().problem(robot.gate.motor_temp_limit_c) is None
        elif kind == "policy":
            low.policy.offset = np.full(12, ev[1])
        elif kind == "walk":  # a stretch of good messages at 50 Hz: the robot stands up and walks
            for _ in range(ev[1]):
                robot._on_message("sport", world.message("sport", robot.clock, (0.0, 0.0, 0.0), 0.0, (0, 0, 0)))
                lowstate()
                step()
            continue
        step()
    return seen


# -- the default run: derandomized, a few thousand inputs in all -----------------------------

_FAST = dict(deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow,
                                                                                      HealthCheck.data_too_large])

#: Examples per target in the default run.
N_FAST = {"sport": 300, "lowlevel": 100, "selector": 600, "gate": 2000}


@pytest.fixture(scope="module")
def configs():
    return {"sport": harness_config("go2.odometry_source=auto", "go2.odometry_start_window_s=0.3",
                                    "go2.geofence_radius_m=1.0"),
            "lowlevel": harness_config("go2.odometry_start_window_s=0.3", "go2.geofence_radius_m=1.5",
                                       "go2.stand_ramp_s=0.2", mode="lowlevel")}


@pytest.mark.integration
@settings(max_examples=N_FAST["sport"], **_FAST)
@given(events=st.lists(SPORT_EVENT, min_size=5, max_size=60))
def test_sport_mode_never_sends_a_bad_move(configs, events):
    check_sport_sequence(configs["sport"], events)


@pytest.mark.integration
@settings(max_examples=N_FAST["lowlevel"], **_FAST)
@given(events=st.lists(LOW_EVENT, min_size=5, max_size=40))
def test_lowlevel_never_writes_a_bad_lowcmd(configs, events):
    check_lowlevel_sequence(configs["lowlevel"], events)


quat_scale = st.sampled_from([1.0] * 6 + [1.02, 1.3, 0.0, math.nan])
delta = mostly(st.floats(-0.05, 0.05), BAD + [5.0, -5.0], 8)  # a step, or garbage, or a frame jump
ODOM = st.tuples(st.sampled_from(["lio", "sport"]), st.tuples(delta, delta, delta), st.floats(-0.1, 0.1),
                 quat_scale, st.tuples(speed, speed, speed), st.sampled_from([0.02] * 5 + [0.0, -0.02, 0.5, 3.0]),
                 st.sampled_from([0.0, 0.02, 0.02, 0.1, 0.6]), st.booleans())


def check_selector(mode, items) -> None:
    s = OdometrySelector(mode, stale_s=0.5, start_window_s=0.3)
    now, stamps, last_t = 0.0, {"lio": 10.0, "sport": 20.0}, -math.inf
    pos, yaw = {"lio": np.zeros(3), "sport": np.array([3.0, 1.0, 0.0])}, {"lio": 0.0, "sport": 1.0}
    epoch = 0
    for source, dp, dyaw, scale, v, dstamp, dt, still in items:
        now += dt
        stamps[source] += dstamp
        with np.errstate(invalid="ignore"):
            pos[source] = pos[source] + np.asarray(dp)
        yaw[source] += dyaw
        o = Odometry(now, pos[source].copy(), np.array(_quat(yaw[source], scale)), np.array(v), np.zeros(3))
        if not np.all(np.isfinite(pos[source])):
            pos[source] = np.zeros(3)  # the garbage was one message's
        s.offer(source, o, now, stamps[source])
        s.select(now, commanded_still=still)
        cur = s.current()
        if cur is None:
            continue
        pose, arrival = cur
        assert odometry_problem(pose) is None and abs(np.linalg.norm(pose.q) - 1) < 1e-9
        assert s.epoch >= epoch and (s.epoch > epoch or pose.t_s >= last_t)  # one source: never back in time
        epoch, last_t = s.epoch, pose.t_s
        assert s.active in ("lio", "sport") and (mode == "auto" or s.active == mode)
        assert s.active not in s.discontinuous or now - arrival >= 0  # a jumped source is only ever stale


@pytest.mark.integration
@settings(max_examples=N_FAST["selector"], **_FAST)
@given(mode=st.sampled_from(["auto", "lio", "sport"]), items=st.lists(ODOM, max_size=25))
def test_the_odometry_selector_only_returns_good_poses(mode, items):
    check_selector(mode, items)


ENV = SpeedEnvelope(load_config().envelope, 0.02)  # the default envelope at 50 Hz


def check_gate(v, p, yaw, scale, age, radius):
    """What the bridge's shaping (envelope, fence, fit) makes of any command passes the gate's
    checks when the pose is good, and the gate refuses a bad pose: it never accepts a command that
    breaks an invariant."""
    from aprebot.robot.go2.gate import fit_envelope

    g = SafetyGate(stale_s=0.5, robot_radius_m=0.35, motor_temp_limit_c=75.0)
    fence = Geofence(radius_m=radius, lookahead_s=0.5)
    o = Odometry(10.0, np.array([p[0], p[1], 0.3]), np.array(_quat(yaw, scale)), np.zeros(3), np.zeros(3))
    problem = g.velocity_problem(v, o, 10.0, 10.0 + age, ENV, fence)
    if problem is None:
        c = np.asarray(v, dtype=float)
        assert np.all(np.isfinite(c)) and ENV.contains(c, tol=1e-6) and _fence_ok(fence, o, c)
        assert odometry_problem(o) is None and age <= 0.5
    if odometry_problem(o) is None and abs(age) <= 0.5 and np.all(np.isfinite(v)):
        shaped = ENV.clip(v)
        lim = fence.limit_body(o.p[:2], o.yaw, shaped[:2])
        shaped = fit_envelope(np.array([lim[0], lim[1], shaped[2]]), ENV)
        assert g.velocity_problem(shaped, o, 10.0, 10.0 + age, ENV, fence) is None, (shaped, o.p)


@pytest.mark.integration
@settings(max_examples=N_FAST["gate"], **_FAST)
@given(v=st.tuples(speed, speed, speed), p=st.tuples(st.floats(-4, 4), st.floats(-4, 4)), yaw=st.floats(-7, 7),
       scale=quat_scale, age=st.sampled_from([0.0, 0.1, 0.49, 0.6, -0.7, 5.0]), radius=st.floats(0.2, 3.0))
def test_the_gate_accepts_only_safe_commands(v, p, yaw, scale, age, radius):
    check_gate(v, p, yaw, scale, age, radius)


# -- the slow run: many more inputs from fixed seeds ------------------------------------------

_SLOW = dict(deadline=None, database=None, suppress_health_check=list(HealthCheck))
#: Examples per target in the slow run (about 10 minutes on one core).
N_SLOW = {"sport": 3000, "lowlevel": 1500, "selector": 10000, "gate": 10000}


@pytest.mark.slow
@seed(2022)
@settings(max_examples=N_SLOW["sport"], **_SLOW)
@given(events=st.lists(SPORT_EVENT, min_size=1, max_size=120))
def test_slow_sport_mode_never_sends_a_bad_move(configs, events):
    check_sport_sequence(configs["sport"], events)


@pytest.mark.slow
@seed(2023)
@settings(max_examples=N_SLOW["lowlevel"], **_SLOW)
@given(events=st.lists(LOW_EVENT, min_size=1, max_size=80))
def test_slow_lowlevel_never_writes_a_bad_lowcmd(configs, events):
    check_lowlevel_sequence(configs["lowlevel"], events)


@pytest.mark.slow
@seed(2024)
@settings(max_examples=N_SLOW["selector"], **_SLOW)
@given(mode=st.sampled_from(["auto", "lio", "sport"]), items=st.lists(ODOM, max_size=60))
def test_slow_the_odometry_selector_only_returns_good_poses(mode, items):
    check_selector(mode, items)


@pytest.mark.slow
@seed(2025)
@settings(max_examples=N_SLOW["gate"], **_SLOW)
@given(v=st.tuples(speed, speed, speed), p=st.tuples(st.floats(-4, 4), st.floats(-4, 4)), yaw=st.floats(-7, 7),
       scale=quat_scale, age=st.sampled_from([0.0, 0.1, 0.49, 0.6, -0.7, 5.0]), radius=st.floats(0.2, 3.0))
def test_slow_the_gate_accepts_only_safe_commands(v, p, yaw, scale, age, radius):
    check_gate(v, p, yaw, scale, age, radius)
