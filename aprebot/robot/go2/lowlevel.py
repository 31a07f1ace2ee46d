"""The Go2 bridge's low-level path: this project's walking policy and the evasive skills on the
joints, over ``rt/lowstate`` (motor states, IMU) and ``rt/lowcmd`` (joint targets and gains).

:class:`LowLevelDriver` runs one thread. Each ``rt/lowstate`` message (the Go2 sends ~500 Hz)
wakes it; at most once per policy period (20 ms, on the first state at or after the schedule, so
a 50 Hz state stream is used as it comes) it computes the next command from the newest state:

- **stand-up ramp** (once the bridge has odometry and a geofence — its ``stand_blocker`` says
  why not yet —, and after every damping): from the measured joint angles to the stand pose over
  ``go2.stand_ramp_s`` at the walking gains, then the policy starts; before the first, nothing is
  sent at all;
- **walking**: :class:`aprebot.robot.walking_policy.WalkingPolicy` (the simulator's policy) on the
  IMU's gyroscope and quaternion, the motors' q and dq (Unitree motor order FR, FL, RR, RL = the
  policy's) and the latest velocity command (shaped by the bridge: envelope, geofence; zero when
  its watchdog tripped), at ``go2.walk_kp_nm_rad`` / ``walk_kd_nms_rad``;
- **a skill** (:meth:`start_skill`): its :class:`aprebot.robot.skill_tables.SkillPlan` rows (targets,
  kp, kd) in place of the policy until the plan ends; then the policy again from zero memory;
- **damping** (kp 0, kd ``go2.damping_kd_nms_rad``) while the e-stop is engaged or the newest
  state is older than ``go2.lowstate_stale_s``: no position target is trusted without a fresh
  measurement or against the operator, and damping lets the robot sink down slowly instead of
  holding a stale pose or falling limp. It cuts a running skill (nothing else does).

Between policy ticks the last command is re-sent at ``go2.lowcmd_rate_hz``. Every write passes
the bridge's :class:`aprebot.robot.go2.gate.SafetyGate` against the newest measured state (targets
clipped into the joint range, gains scaled to the motors' torque limit; a non-finite target or
an out-of-range gain is rejected, and the stand pose at the walking gains is written instead,
ending a skill or restarting the policy). Every LowCmd carries Unitree's CRC
(``unitree_sdk2py.utils.crc``). Dry run: everything runs, nothing is published; the commands that
would go out are counted (``dry_run_lowcmds``) and logged at debug level.

Each ``rt/lowstate`` is checked (:func:`aprebot.robot.go2.gate.joint_state_problem`): a bad one is
dropped and reported to ``on_bad`` (the bridge's ``bad_messages``). It also carries each motor's
temperature and error word (:class:`aprebot.robot.go2.gate.MotorReadout`: a hot or faulted motor
is logged once and refuses skills) and the remote's keys: L2 + B engages the e-stop.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from aprebot.core.log import get_logger
from aprebot.robot.skill_tables import STAND_POSE_RAD, SkillCommand, plan_skill
from aprebot.robot.go2.channels import close_channel
from aprebot.robot.go2.gate import (MotorReadout, SafetyGate, joint_state_problem, remote_keys_of_lowstate,
                                    remote_stop_pressed)
from aprebot.robot.interface import NO_SKILL, SkillState
from aprebot.robot.walking_policy import POLICY_RATE_HZ, WalkingPolicy, gravity_in_body

__all__ = ["LowLevelDriver", "LOWCMD_TOPIC", "LOWSTATE_TOPIC", "N_MOTORS", "new_lowcmd", "lowcmd_targets"]

LOWCMD_TOPIC = "rt/lowcmd"
LOWSTATE_TOPIC = "rt/lowstate"
#: Leg motors driven (of the message's 20 slots), Unitree order FR, FL, RR, RL × hip, thigh, calf.
N_MOTORS = 12
#: Unitree's "no position / velocity target" values of an unused motor slot.
POS_STOP_F = 2.146e9
VEL_STOP_F = 16000.0

_log = get_logger("aprebot.robot.go2.lowlevel")


def new_lowcmd():
    """A LowCmd_ as Unitree's Go2 examples start one: head 0xFE 0xEF, level 0xFF (low level),
    every motor in servo mode 0x01 with no target and zero gains."""
    from unitree_sdk2py.idl.default import unitree_go_msg_dds__LowCmd_

    cmd = unitree_go_msg_dds__LowCmd_()
    cmd.head[0], cmd.head[1] = 0xFE, 0xEF
    cmd.level_flag = 0xFF
    cmd.gpio = 0
    for m in cmd.motor_cmd:
        m.mode, m.q, m.dq, m.kp, m.kd, m.tau = 0x01, POS_STOP_F, VEL_STOP_F, 0.0, 0.0, 0.0
    return cmd


def lowcmd_targets(cmd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q rad, kp, kd), each (12,), of a LowCmd_'s leg motors."""
    ms = cmd.motor_cmd[:N_MOTORS]
    return (np.array([m.q for m in ms], dtype=float), np.array([m.kp for m in ms], dtype=float),
            np.array([m.kd for m in ms], dtype=float))


class LowLevelDriver:
    """The low-level loop of a :class:`aprebot.robot.go2.bridge.Go2Robot` (see the module doc).
    ``g`` the config's ``go2`` section, ``estop`` the bridge's latched
    :class:`aprebot.robot.go2.safety.EStop`, ``now`` the robot clock (s), ``gate`` the bridge's
    :class:`SafetyGate` (built with ``robot.radius_m``) every target goes through; DDS must be
    initialised."""

    def __init__(self, g, *, estop, now, dry_run: bool, gate: SafetyGate, policy: WalkingPolicy | None = None,
                 stand_blocker=None, on_bad=None):
        from unitree_sdk2py.utils.crc import CRC

        self.dry_run = dry_run
        self.estop = estop
        self.now = now
        self.walk_gains = (float(g.walk_kp_nm_rad), float(g.walk_kd_nms_rad))
        self.damping_kd = float(g.damping_kd_nms_rad)
        self.stale_s = float(g.lowstate_stale_s)
        self.ramp_s = float(g.stand_ramp_s)
        self.motor_temp_limit_c = float(g.motor_temp_limit_c)
        self.policy_period_s = 1.0 / POLICY_RATE_HZ
        self.publish_period_s = 1.0 / float(g.lowcmd_rate_hz)
        self.policy = policy if policy is not None else WalkingPolicy()
        self.gate = gate
        self.stand_blocker = stand_blocker if stand_blocker is not None else (lambda: None)
        self.on_bad = on_bad
        self._crc = CRC()
        self._cmd = new_lowcmd()
        self._target = None  # what the phase asks for: (q (12,), kp, kd), before the gate
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._state = None  # (arrival s, q (12,), dq (12,), quat wxyz (4,), gyro body (3,))
        self._motors: MotorReadout | None = None
        self._motor_problem: str | None = None
        self._seq = 0  # states received; the policy acts once per new state at most
        self._acted_seq = 0
        self._velocity = np.zeros(3)
        self.phase = "wait"  # wait (no state yet, or not allowed to stand), ramp, walk, skill, damp
        self._ramp = None  # (t0 s, q0 (12,))
        self._skill = None  # (plan, t0 s)
        self.counters = {"lowcmds_sent": 0, "dry_run_lowcmds": 0, "lowstate_received": 0, "policy_ticks": 0,
                         "stand_ramps": 0, "dampings": 0, "skills_started": 0, "skills_refused": 0,
                         "skills_completed": 0, "skills_cut": 0, "lowcmd_errors": 0, "lowstate_rejected": 0,
                         "motor_warnings": 0, "lowcmds_replaced": 0}
        self._damp_reason = ""
        self._blocked_logged = ""
        self._pub = None
        self._sub = None
        self._open_channels()
        self._running = True
        self._last_publish = -np.inf
        self.heartbeat_s = time.monotonic()  # the loop's last pass (host monotonic s): the bridge's watchdog reads it
        self._thread = None
        self._start_thread()

    def _open_channels(self) -> None:
        """The rt/lowcmd publisher (not in dry run) and the rt/lowstate subscriber."""
        from unitree_sdk2py.core.channel import ChannelPublisher, ChannelSubscriber
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_

        if not self.dry_run:
            self._pub = ChannelPublisher(LOWCMD_TOPIC, LowCmd_)
            self._pub.Init()
        self._sub = ChannelSubscriber(LOWSTATE_TOPIC, LowState_)
        self._sub.Init(self._on_lowstate, 0)

    def _start_thread(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="go2-lowlevel", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        """Whether the loop thread runs."""
        return self._thread is not None and self._thread.is_alive()

    # -- inputs ------------------------------------------------------------------------------

    def _on_lowstate(self, msg) -> None:
        """A DDS listener thread: check the state, keep the newest motor and IMU state and the
        motors' health, engage the e-stop on the remote's L2 + B, wake the loop."""
        try:
            ms = msg.motor_state[:N_MOTORS]
            state = (self.now(), np.array([m.q for m in ms], dtype=float), np.array([m.dq for m in ms], dtype=float),
                     np.array(msg.imu_state.quaternion, dtype=float), np.array(msg.imu_state.gyroscope, dtype=float))
            motors = MotorReadout([m.temperature for m in ms], [(list(m.reserve) or [0])[0] for m in ms],
                                  [m.lost for m in ms])
            keys = remote_keys_of_lowstate(getattr(msg, "wireless_remote", ()))
        except (AttributeError, IndexError, TypeError, ValueError, OverflowError) as exc:
            self._rejected(f"unreadable ({type(exc).__name__}: {exc})")
            return
        if remote_stop_pressed(keys):
            self.estop.engage("Unitree remote L2 + B (rt/lowstate)")
        problem = joint_state_problem(*state[1:])
        if problem:
            self._rejected(problem)
            return
        q = state[3]
        state = state[:3] + (q / np.linalg.norm(q),) + state[4:]
        with self._lock:
            self._state = state
            self._motors = motors
            self._seq += 1
            self.counters["lowstate_received"] += 1
        self._check_motors(motors)
        self._wake.set()

    def _rejected(self, problem: str) -> None:
        with self._lock:
            self.counters["lowstate_rejected"] += 1
        if self.on_bad is not None:
            self.on_bad("lowstate", problem)

    def _check_motors(self, motors: MotorReadout) -> None:
        """Log a motor's problem when it appears (once until it clears), count it."""
        found = motors.problem(self.motor_temp_limit_c)
        text = None if found is None else found[1]
        if text == self._motor_problem:
            return
        self._motor_problem = text
        if text is not None:
            self.counters["motor_warnings"] += 1
            _log.warning("go2_motor_problem", reason=found[0], detail=text, action="skills refused until it clears")
        else:
            _log.info("go2_motor_problem_cleared")

    def motors(self) -> MotorReadout | None:
        """The newest motor readout (temperatures, error words), None before the first state."""
        with self._lock:
            return self._motors

    def set_velocity(self, v) -> None:
        """The shaped velocity command (vx, vy m/s, ω rad/s, body) the policy tracks from now on
        (the bridge's gate passed it; anything non-finite here is zero)."""
        a = np.asarray(v, dtype=float).reshape(3)
        with self._lock:
            self._velocity = np.where(np.isfinite(a), a, 0.0)

    def start_skill(self, command: SkillCommand, plan=None) -> bool:
        """Play ``command``'s joint table (``plan``, else :func:`aprebot.robot.skill_tables.plan_skill`'s)
        from now on, in place of the policy; refused (False, counted) while a skill runs, or while
        the robot is not walking (standing up, damping). The bridge's gate judged it before."""
        with self._lock:
            if self.phase != "walk":
                self.counters["skills_refused"] += 1
                if self.phase != "skill":
                    _log.info("skill_refused", skill=command.name, phase=self.phase, reason="not walking")
                return False
            self._skill = (plan if plan is not None else plan_skill(command), self.now())
            self.phase = "skill"
            self.counters["skills_started"] += 1
        _log.info("skill_started", skill=command.name, duration_s=round(self._skill[0].duration_s, 3))
        return True

    def skill_state(self) -> SkillState:
        with self._lock:
            if self.phase != "skill" or self._skill is None:
                return NO_SKILL
            plan, t0 = self._skill
            return SkillState(True, plan.command.name, max(0.0, plan.duration_s - (self.now() - t0)))

    def state(self):
        """The newest state (arrival s, q, dq, quaternion wxyz, gyro), None before the first."""
        with self._lock:
            return self._state

    # -- the loop ----------------------------------------------------------------------------

    def _loop(self) -> None:
        next_policy = time.monotonic()
        while self._running:
            self._wake.wait(timeout=self.publish_period_s)
            self._wake.clear()
            now = time.monotonic()
            self.heartbeat_s = now
            try:
                if now >= next_policy - 0.25 * self.policy_period_s:
                    if self._policy_tick():
                        next_policy = max(next_policy + self.policy_period_s, now + 0.5 * self.policy_period_s)
                        continue
                if now - self._last_publish >= self.publish_period_s * 0.999 and self.phase != "wait":
                    if self._stale_or_stopped():
                        self._policy_tick()  # damping from a stale state or the e-stop at once
                    else:
                        self._publish()
            except Exception as exc:  # noqa: BLE001 — the loop must not die with the robot standing on it
                _log.error("lowlevel_tick_failed", error=f"{type(exc).__name__}: {exc}", action="damping")
                try:
                    self._send_damping("low-level error")
                except Exception as exc2:  # noqa: BLE001 — keep the loop (and its heartbeat) alive
                    _log.error("lowlevel_damping_failed", error=f"{type(exc2).__name__}: {exc2}")

    def _stale_or_stopped(self) -> bool:
        st = self._state
        return self.estop.engaged or (st is not None and self.now() - st[0] > self.stale_s)

    def _policy_tick(self) -> bool:
        """Compute this period's command from the newest state and publish it; False when there
        is nothing to act on (no state yet, nothing sent yet and not allowed to stand up, or no new
        state since the last tick: the policy never steps twice on one measurement). The e-stop
        and a stale state damp at once (once something was sent: before the first stand-up nothing
        is)."""
        with self._lock:
            st, v, seq = self._state, self._velocity.copy(), self._seq
        if st is None:
            return False
        t = self.now()
        stopped = self.estop.engaged or t - st[0] > self.stale_s
        if self.phase == "wait" and (stopped or self._blocked()):
            return False
        if stopped:
            self._send_damping("e-stop" if self.estop.engaged else f"no rt/lowstate for {t - st[0]:.2f} s")
            return True
        if seq == self._acted_seq:
            return False
        self._acted_seq = seq
        _, q, dq, quat, gyro = st
        if self.phase == "damp" and self._blocked():
            self._send_damping(self._damp_reason)  # stays damped until odometry and the fence allow a stand-up
            return True
        if self.phase in ("wait", "damp"):
            self._ramp = (t, q.copy())
            self.phase = "ramp"
            self.counters["stand_ramps"] += 1
            _log.info("go2_stand_up", ramp_s=self.ramp_s, from_pose=[round(float(x), 3) for x in q])
        kp, kd = self.walk_gains
        if self.phase == "ramp":
            t0, q0 = self._ramp
            a = min(1.0, (t - t0) / self.ramp_s)
            self._set(q0 + a * (STAND_POSE_RAD - q0), kp, kd)
            if a >= 1.0:
                self.policy.reset()
                with self._lock:
                    self.phase = "walk"
                _log.info("go2_walking_policy_started")
            self._publish()
            return True
        if self.phase == "skill":
            plan, t0 = self._skill
            if not plan.done(t - t0):
                ph = plan.at(t - t0)
                self._set(ph.q_rad, ph.kp, ph.kd)
                self._publish()
                return True
            with self._lock:
                self.phase, self._skill = "walk", None
                self.counters["skills_completed"] += 1
            self.policy.reset()  # the policy takes over again from zero memory, as in the simulator
        targets = self.policy.act(gyro, gravity_in_body(quat), v, q, dq)
        self.counters["policy_ticks"] += 1
        self._set(targets, kp, kd)
        self._publish()
        return True

    def _blocked(self) -> bool:
        """Whether the bridge forbids a stand-up now (no odometry or no fence yet, a fault)."""
        why = self.stand_blocker()
        if why and why != self._blocked_logged:
            _log.info("go2_stand_up_waiting", reason=why)
        self._blocked_logged = why or ""
        return bool(why)

    def _send_damping(self, reason: str) -> None:
        """Damp (kp 0, kd ``go2.damping_kd_nms_rad``; the position target is moot) and publish."""
        self._damp(reason)
        st = self.state()
        self._set(np.zeros(N_MOTORS) if st is None else st[1], 0.0, self.damping_kd)
        self._publish()

    def _damp(self, reason: str) -> None:
        with self._lock:
            if self.phase == "damp":
                return
            self.phase, self._skill = "damp", None
            self.counters["dampings"] += 1
        self._damp_reason = reason
        _log.warning("go2_damping", reason=reason, kd=self.damping_kd,
                     action="kp 0 on every joint; stands up again when cleared")

    def _set(self, q, kp, kd) -> None:
        """What this phase asks the joints for (targets rad, kp, kd; (12,) or scalars); the gate
        makes it safe at every write (:meth:`_publish`)."""
        self._target = (np.array(np.broadcast_to(np.asarray(q, dtype=float), (N_MOTORS,))),
                        np.array(np.broadcast_to(np.asarray(kp, dtype=float), (N_MOTORS,))),
                        np.array(np.broadcast_to(np.asarray(kd, dtype=float), (N_MOTORS,))))

    def _gated(self):
        """The write the gate allows for the current target and the newest state: (q, kp, kd).
        A rejected target is replaced by the stand pose at the walking gains (a skill ends, the
        policy restarts), and that, without a measured state, by damping."""
        st = self.state()
        q_meas, dq_meas = (None, None) if st is None else (st[1], st[2])
        q, kp, kd = self._target
        out = self.gate.joints(q, kp, kd, q_meas, dq_meas)
        if out[3] is None:
            return out[:3]
        reason, detail = out[3]
        with self._lock:
            cut = self.phase == "skill"
            if cut:
                self.phase, self._skill = "walk", None
                self.counters["skills_cut"] += 1
            self.counters["lowcmds_replaced"] += 1
        self.gate.reject(reason, detail, action="the stand pose at the walking gains instead"
                         + (" (the skill is cut)" if cut else ""))
        self.policy.reset()
        kp_w, kd_w = self.walk_gains
        self._set(STAND_POSE_RAD, kp_w, kd_w)
        out = self.gate.joints(STAND_POSE_RAD, kp_w, kd_w, q_meas, dq_meas)
        if out[3] is None:
            return out[:3]
        damp_q = np.zeros(N_MOTORS) if q_meas is None else q_meas
        self._set(damp_q, 0.0, self.damping_kd)
        return self.gate.joints(damp_q, 0.0, self.damping_kd, q_meas, dq_meas)[:3]

    def _publish(self) -> None:
        """One actuator write: the current target through the gate, into the LowCmd (CRC), out."""
        self._last_publish = time.monotonic()
        if self._target is None:
            return
        q, kp, kd = self._gated()
        for i, m in enumerate(self._cmd.motor_cmd[:N_MOTORS]):
            m.q, m.dq, m.kp, m.kd, m.tau = float(q[i]), 0.0, float(kp[i]), float(kd[i]), 0.0
        self._cmd.crc = self._crc.Crc(self._cmd)
        if self.dry_run:
            self.counters["dry_run_lowcmds"] += 1
            m = self._cmd.motor_cmd
            _log.debug("dry_run_lowcmd", phase=self.phase, q=[round(m[i].q, 3) for i in range(N_MOTORS)],
                       kp=round(m[0].kp, 2), kd=round(m[0].kd, 2))
            return
        if self._pub.Write(self._cmd):
            self.counters["lowcmds_sent"] += 1
        else:
            self.counters["lowcmd_errors"] += 1

    def emergency_damp(self, reason: str) -> None:
        """Damp now from another thread (the bridge's watchdog) when this loop is dead or stalled;
        a live loop damps by itself on the e-stop the bridge engaged. Nothing when nothing was
        ever sent (the robot was never stood up)."""
        live = self.alive and time.monotonic() - self.heartbeat_s < 0.5
        if self.phase != "wait" and not live:
            self._send_damping(reason)

    def close(self) -> None:
        """Stop the loop; the last commands sent are damping (a few, so one arrives), so the
        motors do not hold a walking target after the bridge is gone."""
        if not self._running:
            return
        self._running = False
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.phase != "wait":  # something was sent: end on damping
            for _ in range(5):
                self._send_damping("bridge closed")
                time.sleep(0.01)
        for end in (self._sub, self._pub):
            close_channel(end)
