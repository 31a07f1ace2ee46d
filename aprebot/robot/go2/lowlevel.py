"""The Go2 bridge's low-level path: this project's walking policy and the evasive skills on the
joints, over ``rt/lowstate`` (motor states, IMU) and ``rt/lowcmd`` (joint targets and gains).

:class:`LowLevelDriver` runs one thread. Each ``rt/lowstate`` message (the Go2 sends ~500 Hz)
wakes it; at most once per policy period (20 ms, on the first state at or after the schedule, so
a 50 Hz state stream is used as it comes) it computes the next command from the newest state:

- **stand-up ramp** (the first state, and after every damping): from the measured joint angles to
  the stand pose over ``go2.stand_ramp_s`` at the walking gains, then the policy starts;
- **walking**: :class:`aprebot.robot.walking_policy.WalkingPolicy` (the simulator's policy) on the
  IMU's gyroscope and quaternion, the motors' q and dq (Unitree motor order FR, FL, RR, RL = the
  policy's) and the latest velocity command (shaped by the bridge: envelope, geofence; zero when
  its watchdog tripped), at ``go2.walk_kp_nm_rad`` / ``walk_kd_nms_rad``;
- **a skill** (:meth:`start_skill`): its :class:`aprebot.core.skills.SkillPlan` rows (targets,
  kp, kd) in place of the policy until the plan ends; then the policy again from zero memory;
- **damping** (kp 0, kd ``go2.damping_kd_nms_rad``) while the e-stop is engaged or the newest
  state is older than ``go2.lowstate_stale_s``: no position target is trusted without a fresh
  measurement or against the operator, and damping lets the robot sink down slowly instead of
  holding a stale pose or falling limp. It cuts a running skill (nothing else does).

Between policy ticks the last command is re-sent at ``go2.lowcmd_rate_hz``. Every LowCmd carries
Unitree's CRC (``unitree_sdk2py.utils.crc``). Dry run: everything runs, nothing is published; the
commands that would go out are counted (``dry_run_lowcmds``) and logged at debug level.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.skills import STAND_POSE_RAD, SkillCommand, plan_skill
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
    :class:`aprebot.robot.go2.safety.EStop`, ``now`` the robot clock (s); DDS must be initialised."""

    def __init__(self, g, *, estop, now, dry_run: bool, policy: WalkingPolicy | None = None):
        from unitree_sdk2py.core.channel import ChannelPublisher, ChannelSubscriber
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_
        from unitree_sdk2py.utils.crc import CRC

        self.dry_run = dry_run
        self.estop = estop
        self.now = now
        self.walk_gains = (float(g.walk_kp_nm_rad), float(g.walk_kd_nms_rad))
        self.damping_kd = float(g.damping_kd_nms_rad)
        self.stale_s = float(g.lowstate_stale_s)
        self.ramp_s = float(g.stand_ramp_s)
        self.policy_period_s = 1.0 / POLICY_RATE_HZ
        self.publish_period_s = 1.0 / float(g.lowcmd_rate_hz)
        self.policy = policy if policy is not None else WalkingPolicy()
        self._crc = CRC()
        self._cmd = new_lowcmd()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._state = None  # (arrival s, q (12,), dq (12,), quat wxyz (4,), gyro body (3,))
        self._seq = 0  # states received; the policy acts once per new state at most
        self._acted_seq = 0
        self._velocity = np.zeros(3)
        self.phase = "wait"  # wait (no state yet), ramp, walk, skill, damp
        self._ramp = None  # (t0 s, q0 (12,))
        self._skill = None  # (plan, t0 s)
        self.counters = {"lowcmds_sent": 0, "dry_run_lowcmds": 0, "lowstate_received": 0, "policy_ticks": 0,
                         "stand_ramps": 0, "dampings": 0, "skills_started": 0, "skills_refused": 0,
                         "skills_completed": 0, "lowcmd_errors": 0}
        self._damp_reason = ""
        self._pub = None
        if not dry_run:
            self._pub = ChannelPublisher(LOWCMD_TOPIC, LowCmd_)
            self._pub.Init()
        self._sub = ChannelSubscriber(LOWSTATE_TOPIC, LowState_)
        self._sub.Init(self._on_lowstate, 0)
        self._running = True
        self._last_publish = -np.inf
        self._thread = threading.Thread(target=self._loop, name="go2-lowlevel", daemon=True)
        self._thread.start()

    # -- inputs ------------------------------------------------------------------------------

    def _on_lowstate(self, msg) -> None:
        """A DDS listener thread: keep the newest motor and IMU state, wake the loop."""
        try:
            ms = msg.motor_state[:N_MOTORS]
            state = (self.now(), np.array([m.q for m in ms], dtype=float), np.array([m.dq for m in ms], dtype=float),
                     np.array(msg.imu_state.quaternion, dtype=float), np.array(msg.imu_state.gyroscope, dtype=float))
        except (AttributeError, IndexError, TypeError, ValueError):
            return
        if not all(np.all(np.isfinite(a)) for a in state[1:]):
            return
        with self._lock:
            self._state = state
            self._seq += 1
            self.counters["lowstate_received"] += 1
        self._wake.set()

    def set_velocity(self, v) -> None:
        """The shaped velocity command (vx, vy m/s, ω rad/s, body) the policy tracks from now on."""
        with self._lock:
            self._velocity = np.asarray(v, dtype=float).reshape(3).copy()

    def start_skill(self, command: SkillCommand) -> bool:
        """Play ``command``'s joint table from now on, in place of the policy; refused (False,
        counted) while a skill runs, or while the robot is not walking (standing up, damping)."""
        with self._lock:
            if self.phase != "walk":
                self.counters["skills_refused"] += 1
                if self.phase != "skill":
                    _log.info("skill_refused", skill=command.name, phase=self.phase, reason="not walking")
                return False
            self._skill = (plan_skill(command), self.now())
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
                self._send_damping("low-level error")

    def _stale_or_stopped(self) -> bool:
        st = self._state
        return self.estop.engaged or (st is not None and self.now() - st[0] > self.stale_s)

    def _policy_tick(self) -> bool:
        """Compute this period's command from the newest state and publish it; False when there
        is nothing to act on (no state yet, or no new state since the last tick: the policy never
        steps twice on one measurement). The e-stop and a stale state damp at once."""
        with self._lock:
            st, v, seq = self._state, self._velocity.copy(), self._seq
        if st is None:
            return False
        t = self.now()
        if self.estop.engaged or t - st[0] > self.stale_s:
            self._send_damping("e-stop" if self.estop.engaged else f"no rt/lowstate for {t - st[0]:.2f} s")
            return True
        if seq == self._acted_seq:
            return False
        self._acted_seq = seq
        _, q, dq, quat, gyro = st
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
        q = np.broadcast_to(np.asarray(q, dtype=float), (N_MOTORS,))
        kp = np.broadcast_to(np.asarray(kp, dtype=float), (N_MOTORS,))
        kd = np.broadcast_to(np.asarray(kd, dtype=float), (N_MOTORS,))
        for i, m in enumerate(self._cmd.motor_cmd[:N_MOTORS]):
            m.q, m.dq, m.kp, m.kd, m.tau = float(q[i]), 0.0, float(kp[i]), float(kd[i]), 0.0
        self._cmd.crc = self._crc.Crc(self._cmd)

    def _publish(self) -> None:
        self._last_publish = time.monotonic()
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

    def close(self) -> None:
        """Stop the loop; the last commands sent are damping (a few, so one arrives), so the
        motors do not hold a walking target after the bridge is gone."""
        if not self._running:
            return
        self._running = False
        self._wake.set()
        self._thread.join(timeout=2.0)
        if self.phase != "wait":  # something was sent: end on damping
            for _ in range(5):
                self._send_damping("bridge closed")
                time.sleep(0.01)
        for end in (self._sub, self._pub):
            if end is not None:
                try:
                    end.Close()
                except Exception:  # noqa: BLE001 — closing on the way out
                    pass
