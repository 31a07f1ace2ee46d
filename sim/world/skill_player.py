"""Plays an evasive skill (:mod:`aprebot.robot.skill_tables`) on the simulated Go2's servos.

While a skill runs, :meth:`SkillPlayer.update` writes its joint targets into ``data.ctrl`` and
its gains into the model's servos (kp, kd; the motor's back-EMF term stays, so the torque–speed
limit holds at any gain) in place of the walking policy; when it ends the walking policy's gains
come back and :class:`aprebot_sim.world.locomotion.Locomotion` takes over (its memory reset). The model
must be this robot's own (gains are model parameters).

:class:`SkillRig` tries skills from randomised entry states (:class:`SkillStart`: walking in any
direction up to 1 m/s, turning up to ±2 rad/s, any gait phase and heading) under randomised
dynamics (foot friction, a payload on the trunk, motor strength, a delay on the joint commands),
always handing back to the walking policy after the skill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from aprebot.robot.skill_tables import SkillCommand, SkillPlan, plan_skill
from aprebot_sim.world.go2 import Go2, servo_bias

__all__ = ["SkillPlayer", "SkillRig", "SkillStart", "SkillOutcome", "SKILL_GOALS", "skill_metrics",
           "SETTLE_SPEED_M_S"]

#: Each skill's goal, (trace column, sign, goal, t_read s): reached when sign·trace[:, column] ≥
#: goal — displacement m (forward col 1, left col 2; the hop's sign is its direction's) or the
#: lowest foot's height m (col 4: the jump's clearance) — or, for the crouch, when the base height
#: (col 3) is at or below it; ``t_read`` is when a mover's progress is read (its time goal from
#: standing; see ``aprebot bench skills``).
SKILL_GOALS = {
    "hop": (2, 1.0, 0.30, 0.36), "dash": (1, 1.0, 0.35, 0.42), "backoff": (1, -1.0, 0.30, 0.40),
    "crouch": (3, -1.0, 0.18, None), "jump": (4, 1.0, 0.15, None),
}
#: Back to walking: the base's planar speed under this, m/s.
SETTLE_SPEED_M_S = 0.2


class SkillPlayer:
    """Runs one skill at a time on ``go2`` in ``model`` (its own copy). ``strength`` multiplies a
    skill's gains (kp, kd), as the motors' strength (:mod:`aprebot_sim.world.dynamics`) scales
    the walking gains in the model: pass the model's motor strength."""

    def __init__(self, model: mujoco.MjModel, go2: Go2, strength: float = 1.0):
        self.model = model
        self.go2 = go2
        self.strength = float(strength)
        ids = go2.actuator_ids
        self._ids = ids
        self.rebase(go2.back_emf_nms_rad)
        self.plan: SkillPlan | None = None
        self.t0_s = 0.0
        self._gains: tuple[float, float] | None = None
        #: Skills completed, and skills asked for while one was running (ignored).
        self.completed = 0
        self.refused = 0

    @property
    def active(self) -> bool:
        return self.plan is not None

    def rebase(self, back_emf_nms_rad) -> None:
        """Take the model's current servo gains as the walking policy's and ``back_emf_nms_rad``
        (12,) N·m·s/rad as the motors' back-EMF k (after the rig changed the motors' strength);
        call with no skill running."""
        ids = self._ids
        self._walk_gain = self.model.actuator_gainprm[ids, 0].copy()
        self._walk_bias = self.model.actuator_biasprm[ids, :3].copy()
        self._k = np.asarray(back_emf_nms_rad, dtype=float).copy()
        self._gains = None

    def start(self, command: SkillCommand, t_s: float, params=None) -> bool:
        """Begin ``command`` at ``t_s`` (s), its table from ``params`` (the shipped ones by
        default); refused (False) while another skill runs."""
        if self.plan is not None:
            self.refused += 1
            return False
        return self.start_plan(plan_skill(command, params), t_s)

    def start_plan(self, plan: SkillPlan, t_s: float) -> bool:
        """Begin the already-built ``plan`` at ``t_s`` (s); refused (False, counted in
        :attr:`refused`) while another skill runs, and a plan without phases is refused with a
        ValueError."""
        if self.plan is not None:
            self.refused += 1
            return False
        if not plan.phases:
            raise ValueError(f"skill plan {plan.command.name!r} has no phases")
        self.plan = plan
        self.t0_s = float(t_s)
        self._gains = None
        return True

    def servo_command(self) -> tuple[np.ndarray, np.ndarray]:
        """The gains the player asks of the servos now: (gainprm[0] (12,), biasprm[0:3] (12, 3)),
        the skill's or the walking policy's (what :class:`SkillRig` delays with the targets)."""
        if self._gains is None:
            return self._walk_gain, self._walk_bias
        kp, kd = self._scaled(self._gains)
        return np.full(len(self._ids), kp), servo_bias(kp, kd, self._k)

    def _scaled(self, gains: tuple[float, float]) -> tuple[float, float]:
        """A skill's (kp, kd) times :attr:`strength`."""
        s = self.strength
        return gains if s == 1.0 else (gains[0] * s, gains[1] * s)

    def remaining_s(self, t_s: float) -> float:
        return 0.0 if self.plan is None else max(0.0, self.plan.duration_s - (t_s - self.t0_s))

    def update(self, data: mujoco.MjData, t_s: float) -> bool:
        """Write this tick's targets and gains; returns False (and restores the walking gains)
        once the skill is over, when the walking policy should run instead."""
        plan = self.plan
        if plan is None:
            return False
        tau = t_s - self.t0_s
        if plan.done(tau):
            self._set_gains(None)
            self.plan = None
            self.completed += 1
            return False
        ph = plan.at(tau)
        self._set_gains((ph.kp, ph.kd))
        data.ctrl[self._ids] = ph.q_rad
        return True

    def drive(self, data: mujoco.MjData, t_s: float, loco, velocity=(0.0, 0.0, 0.0)) -> bool:
        """Set this tick's joint targets: the running skill's, else the walking policy's
        (``loco.update``). The tick a skill ends, the walking policy restarts from zero memory and
        slew on ``velocity`` (vx, vy m/s, ω rad/s, body). Returns whether the skill drove."""
        if self.plan is not None:
            if self.update(data, t_s):
                return True
            loco.reset()
            loco.set_command(*velocity)
        loco.update(data)
        return False

    def _set_gains(self, gains: tuple[float, float] | None) -> None:
        if gains == self._gains:
            return
        m, ids = self.model, self._ids
        if gains is None:
            m.actuator_gainprm[ids, 0] = self._walk_gain
            m.actuator_biasprm[ids, :3] = self._walk_bias
        else:
            kp, kd = self._scaled(gains)
            m.actuator_gainprm[ids, 0] = kp
            m.actuator_biasprm[ids, :3] = servo_bias(kp, kd, self._k)
        self._gains = gains

    def cancel(self) -> None:
        """Stop the skill now and give the servos back to the walking policy."""
        self._set_gains(None)
        self.plan = None


@dataclass(frozen=True)
class SkillStart:
    """A start for a skill: the robot walks at ``entry_cmd`` (vx, vy m/s, ω rad/s, body) for
    ``walk_s`` before it (which also sets the gait phase it enters with), heading ``yaw_rad``
    (W); and the dynamics: the feet's sliding ``friction``, ``payload_kg`` added to the trunk's
    mass (a point mass at its centre of mass), ``strength`` multiplying the motors' stall torques
    (the servos' force limits) and their back-EMF k alike (the torque–speed line keeps its
    no-load speed; the PD gains stay, so inside the line the servo law is unchanged), ``delay_s`` by which joint commands (targets and gains) reach
    the servos late (rounded to physics steps). ``mass_scale`` multiplies the trunk's own mass
    (before the payload). The default is :meth:`nominal`: standing, nominal dynamics."""

    entry_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    walk_s: float = 0.8
    mass_scale: float = 1.0
    friction: float = 0.8
    yaw_rad: float = 0.0
    payload_kg: float = 0.0
    strength: float = 1.0
    delay_s: float = 0.0

    #: Ranges :meth:`random` draws from.
    ENTRY_SPEED_MAX_M_S = 1.0
    ENTRY_YAW_RATE_MAX_RAD_S = 2.0
    WALK_S = (0.6, 1.4)
    FRICTION = (0.4, 1.2)
    PAYLOAD_KG = (0.0, 3.0)
    STRENGTH = (0.8, 1.1)
    DELAY_S = (0.0, 0.04)

    def __post_init__(self) -> None:
        for name in ("walk_s", "mass_scale", "friction", "yaw_rad", "payload_kg", "strength", "delay_s"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"SkillStart.{name} must be finite, got {v!r}")
        if not (self.walk_s >= 0 and self.mass_scale > 0 and self.friction > 0 and self.payload_kg >= 0
                and self.strength > 0 and self.delay_s >= 0):
            raise ValueError(f"SkillStart: walk_s {self.walk_s} s, payload_kg {self.payload_kg} and delay_s "
                             f"{self.delay_s} s must be >= 0; mass_scale {self.mass_scale}, friction "
                             f"{self.friction} and strength {self.strength} > 0")

    @classmethod
    def nominal(cls) -> "SkillStart":
        """Standing still, friction 0.8, no payload, full strength, no delay."""
        return cls()

    @classmethod
    def random(cls, rng: np.random.Generator, dynamics: bool = False) -> "SkillStart":
        """A random entry: planar velocity command up to 1 m/s in any direction (body frame, the
        speed uniform), yaw rate uniform in ±2 rad/s, walk-in 0.6–1.4 s (any gait phase), any
        heading. With ``dynamics`` also random dynamics: friction 0.4–1.2, payload 0–3 kg,
        strength ×0.8–1.1, delay 0–40 ms; else the nominal ones."""
        speed = float(rng.uniform(0.0, cls.ENTRY_SPEED_MAX_M_S))
        angle = float(rng.uniform(-math.pi, math.pi))
        cmd = (speed * math.cos(angle), speed * math.sin(angle),
               float(rng.uniform(-cls.ENTRY_YAW_RATE_MAX_RAD_S, cls.ENTRY_YAW_RATE_MAX_RAD_S)))
        walk_s = float(rng.uniform(*cls.WALK_S))
        yaw = float(rng.uniform(-math.pi, math.pi))
        if not dynamics:
            return cls(cmd, walk_s, yaw_rad=yaw)
        return cls(cmd, walk_s, yaw_rad=yaw, friction=float(rng.uniform(*cls.FRICTION)),
                   payload_kg=float(rng.uniform(*cls.PAYLOAD_KG)), strength=float(rng.uniform(*cls.STRENGTH)),
                   delay_s=float(rng.uniform(*cls.DELAY_S)))


@dataclass(frozen=True)
class SkillOutcome:
    """What one skill did, from its start: ``trace`` rows (t s, forward m, left m in the start's
    heading frame, base height m, lowest foot height m, tilt rad, base planar speed m/s world) per
    control tick, through the skill and ``after_s`` of walking after it; ``fallen`` at any time; ``energy_j`` Σ|τ·q̇|·dt over
    the skill; ``duration_s`` of the skill."""

    trace: np.ndarray
    fallen: bool
    energy_j: float
    duration_s: float
    base_height0_m: float

    def first_time(self, column: int, threshold: float, sign: float = 1.0) -> float | None:
        """First time (s) at which ``sign·trace[:, column] ≥ threshold``, else None."""
        k = np.flatnonzero(sign * self.trace[:, column] >= threshold)
        return float(self.trace[k[0], 0]) if len(k) else None

    def settle_s(self, speed_m_s: float = 0.2, window_s: float = 0.1) -> float | None:
        """Seconds after the skill's end until the base's planar speed, averaged over
        ``window_s``, is below ``speed_m_s`` (back to walking), else None; None after a fall."""
        if self.fallen:
            return None
        tr = self.trace
        n = max(1, int(round(window_s / 0.02)))
        after = np.flatnonzero(tr[:, 0] >= self.duration_s - 1e-9)
        for i in after:
            if i + 1 >= n and float(np.mean(tr[i + 1 - n:i + 1, 6])) < speed_m_s:
                return max(0.0, float(tr[i, 0] - self.duration_s))
        return None


class SkillRig:
    """One Go2 on a flat floor to try skills on: walk in, play a skill, walk on (zero command),
    under the start's dynamics (restored after every run)."""

    def __init__(self, go2_params=None, loco_params=None, policy=None):
        from aprebot_sim.world.go2 import Go2Settings, add_ground, go2_spec
        from aprebot_sim.world.locomotion import Locomotion, LocomotionSettings, WalkingPolicy

        spec = go2_spec(go2_params or Go2Settings(body_hulls=False))
        add_ground(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.go2 = Go2(self.model)
        self.loco = Locomotion(self.model, self.go2, loco_params or LocomotionSettings(),
                               policy or WalkingPolicy())
        self.player = SkillPlayer(self.model, self.go2)
        m, g = self.model, self.go2
        ids = g.actuator_ids
        self._mass0 = float(m.body_mass[g.base_body_id])
        self._fric0 = m.geom_friction[g.foot_geom_ids, 0].copy()
        self._force0 = m.actuator_forcerange[ids].copy()
        self._bias0 = m.actuator_biasprm[ids, :3].copy()
        self._gain0 = m.actuator_gainprm[ids, 0].copy()
        self._damp0 = m.dof_damping[g.dof_adr].copy()
        self._k0 = g.back_emf_nms_rad.copy()
        #: The joint commands waiting to reach the servos: (ctrl, gain, bias) per control tick.
        self._queue: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._delay_steps = 0

    def apply_dynamics(self, start: "SkillStart") -> None:
        """Set the start's friction, payload, motor strength and command delay in the model."""
        m, g = self.model, self.go2
        ids = g.actuator_ids
        m.body_mass[g.base_body_id] = self._mass0 * start.mass_scale + start.payload_kg
        m.geom_friction[g.foot_geom_ids, 0] = start.friction
        k = self._k0 * start.strength  # the torque–speed line: stall torque scaled, no-load speed kept
        m.actuator_forcerange[ids] = self._force0 * start.strength
        m.dof_damping[g.dof_adr] = self._damp0 - self._k0 + k
        bias = self._bias0.copy()
        bias[:, 2] += k - self._k0
        m.actuator_biasprm[ids, :3] = bias
        m.actuator_gainprm[ids, 0] = self._gain0
        self.player.rebase(k)
        self._delay_steps = int(round(start.delay_s / m.opt.timestep))

    def restore_dynamics(self) -> None:
        """Back to the model's own dynamics (nominal strength, friction, mass, no delay)."""
        m, g = self.model, self.go2
        ids = g.actuator_ids
        self.player.cancel()
        m.body_mass[g.base_body_id] = self._mass0
        m.geom_friction[g.foot_geom_ids, 0] = self._fric0
        m.actuator_forcerange[ids] = self._force0
        m.dof_damping[g.dof_adr] = self._damp0
        m.actuator_biasprm[ids, :3] = self._bias0
        m.actuator_gainprm[ids, 0] = self._gain0
        self.player.rebase(self._k0)
        self._delay_steps = 0
        self._queue = []

    def prime_commands(self) -> None:
        """Start the command delay line from what the servos hold now (``data.ctrl`` and the
        player's gains): call after ``Go2.reset``, so the first delayed ticks keep the pose."""
        gain, bias = self.player.servo_command()
        self._queue = [(self.data.ctrl[self.go2.actuator_ids].copy(), np.array(gain, dtype=float),
                        np.array(bias, dtype=float))]

    def _advance(self) -> None:
        """The physics of one control tick: the joint commands just written (``data.ctrl`` and
        the player's gains) reach the servos ``_delay_steps`` physics steps late."""
        m, d, n, ids = self.model, self.data, self.loco.substeps, self.go2.actuator_ids
        if self._delay_steps == 0:
            mujoco.mj_step(m, d, nstep=n)
            return
        gain, bias = self.player.servo_command()
        self._queue.append((d.ctrl[ids].copy(), np.array(gain, dtype=float), np.array(bias, dtype=float)))
        keep = self._delay_steps // n + 2
        if len(self._queue) > keep:
            del self._queue[:len(self._queue) - keep]
        last = len(self._queue) - 1
        applied = None
        for j in range(n):
            # the command issued k ticks ago arrives at step k·n + delay of its tick
            back = -((j - self._delay_steps) // n)  # ceil((delay − j) / n) ticks back, ≥ 0
            idx = max(0, last - back)
            if idx != applied:
                ctrl, g_, b_ = self._queue[idx]
                d.ctrl[ids] = ctrl
                m.actuator_gainprm[ids, 0] = g_
                m.actuator_biasprm[ids, :3] = b_
                applied = idx
            mujoco.mj_step(m, d)

    def walk(self, velocity: tuple[float, float, float], start: SkillStart = SkillStart(),
             seconds: float = 1.0) -> SkillOutcome:
        """The reference: from the same start, the walking policy asked for ``velocity`` (vx, vy
        m/s, ω rad/s, body) for ``seconds`` instead of a skill (same trace columns)."""
        return self.run(None, start, after_s=seconds, velocity=velocity)

    def run(self, command: SkillCommand | SkillPlan | None, start: SkillStart = SkillStart(), after_s: float = 1.0,
            params=None, velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SkillOutcome:
        """Walk in from ``start``, play ``command`` (a command, its table from ``params``, or a
        built plan; None: keep walking at ``velocity``), then walk at ``velocity`` for
        ``after_s``; the model's dynamics are restored afterwards."""
        m, d, g, loco = self.model, self.data, self.go2, self.loco
        mujoco.mj_resetData(m, d)
        self.restore_dynamics()
        try:
            self.apply_dynamics(start)
            g.reset(d, yaw=start.yaw_rad)
            self.prime_commands()
            loco.reset()
            loco.set_command(*start.entry_cmd)
            for _ in range(int(round(start.walk_s / 0.02))):
                loco.update(d)
                self._advance()
            p0 = g.base_position(d)
            yaw = g.base_yaw(d)
            c, s = math.cos(yaw), math.sin(yaw)
            if command is not None:
                plan = command if isinstance(command, SkillPlan) else plan_skill(command, params)
                self.player.start_plan(plan, 0.0)
                duration = plan.duration_s
            else:
                duration = 0.0
                loco.set_command(*velocity)
            rows, fallen, energy = [], False, 0.0
            t = 0.0
            v = g.base_dof_adr
            while t < duration + after_s - 1e-9:
                drove = self.player.drive(d, t, loco, velocity)
                self._advance()
                t += 0.02
                if drove:
                    energy += g.mechanical_power_w(d) * 0.02
                p = d.qpos[g.base_qpos_adr:g.base_qpos_adr + 3]
                dx, dy = p[0] - p0[0], p[1] - p0[1]
                foot = float(np.min(d.geom_xpos[g.foot_geom_ids, 2] - g.foot_radius_m))
                rows.append((t, c * dx + s * dy, -s * dx + c * dy, float(p[2]), foot, g.tilt_rad(d),
                             math.hypot(float(d.qvel[v]), float(d.qvel[v + 1]))))
                fallen = fallen or g.fallen(d)[0]
        finally:
            self.restore_dynamics()
        return SkillOutcome(np.array(rows), bool(fallen), float(energy), duration, float(p0[2]))


def skill_metrics(name: str, outcome: SkillOutcome, direction: float = 1.0) -> dict:
    """The skill's figures from one outcome: ``t_reach_s`` (time to its goal,
    :data:`SKILL_GOALS`; None if not within the skill), ``reach`` (m: displacement, base height or
    foot clearance reached within the skill), ``end_m`` (a mover's displacement at the skill's
    end, m), ``fallen``, ``max_tilt_rad``, ``energy_j``, ``drift_m`` (m off the skill's line at
    the end of the trace), ``settle_s`` (s after the skill until the base's planar speed is under
    :data:`SETTLE_SPEED_M_S`; None if never, or fallen)."""
    tr = outcome.trace
    during = tr[:, 0] <= outcome.duration_s + 1e-9
    col, sign, goal, _ = SKILL_GOALS[name]
    if name == "hop":
        sign = 1.0 if direction >= 0 else -1.0
    t = outcome.first_time(col, -goal if name == "crouch" else goal, sign)
    if name in ("hop", "dash", "backoff"):
        reach = float(np.max(sign * tr[during, col]))
        end = float(sign * tr[during, col][-1])
        drift = float(abs(tr[-1, 1 if name == "hop" else 2]))
    else:
        reach = float(np.min(tr[during, 3])) if name == "crouch" else float(np.max(tr[during, 4]))
        end = 0.0
        drift = float(math.hypot(tr[-1, 1], tr[-1, 2]))
    if t is not None and t > outcome.duration_s:
        t = None
    return {"t_reach_s": t, "reach": reach, "end_m": end, "fallen": bool(outcome.fallen),
            "max_tilt_rad": float(tr[:, 5].max()), "energy_j": float(outcome.energy_j), "drift_m": drift,
            "settle_s": outcome.settle_s(SETTLE_SPEED_M_S)}
