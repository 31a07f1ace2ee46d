"""Plays an evasive skill (:mod:`aprebot.robot.skills`) on the simulated Go2's servos.

While a skill runs, :meth:`SkillPlayer.update` writes its joint targets into ``data.ctrl`` and
its gains into the model's servos (kp, kd; the motor's back-EMF term stays, so the torque–speed
limit holds at any gain) in place of the walking policy; when it ends the walking policy's gains
come back and :class:`aprebot_sim.locomotion.Locomotion` takes over (its memory reset). The model
must be this robot's own (gains are model parameters).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from aprebot.core.skills import SkillCommand, SkillPlan, plan_skill
from aprebot_sim.go2 import Go2, servo_bias

__all__ = ["SkillPlayer", "SkillRig", "SkillStart", "SkillOutcome"]


class SkillPlayer:
    """Runs one skill at a time on ``go2`` in ``model`` (its own copy)."""

    def __init__(self, model: mujoco.MjModel, go2: Go2):
        self.model = model
        self.go2 = go2
        ids = go2.actuator_ids
        self._ids = ids
        self._walk_gain = model.actuator_gainprm[ids, 0].copy()
        self._walk_bias = model.actuator_biasprm[ids, :3].copy()
        self._k = go2.back_emf_nms_rad.copy()
        self.plan: SkillPlan | None = None
        self.t0_s = 0.0
        self._gains: tuple[float, float] | None = None
        #: Skills completed, and skills asked for while one was running (ignored).
        self.completed = 0
        self.refused = 0

    @property
    def active(self) -> bool:
        return self.plan is not None

    def start(self, command: SkillCommand, t_s: float, params=None) -> bool:
        """Begin ``command`` at ``t_s`` (s), its table from ``params`` (the shipped ones by
        default); refused (False) while another skill runs."""
        if self.plan is not None:
            self.refused += 1
            return False
        self.plan = plan_skill(command, params)
        self.t0_s = float(t_s)
        self._gains = None
        return True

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
            kp, kd = gains
            m.actuator_gainprm[ids, 0] = kp
            m.actuator_biasprm[ids, :3] = servo_bias(kp, kd, self._k)
        self._gains = gains

    def cancel(self) -> None:
        """Stop the skill now and give the servos back to the walking policy."""
        self._set_gains(None)
        self.plan = None


@dataclass(frozen=True)
class SkillStart:
    """A randomised start for a skill: the robot walks at ``entry_cmd`` (vx, vy m/s, ω rad/s,
    body) for ``walk_s`` before it; ``mass_scale`` multiplies the trunk's mass, ``friction`` is the
    feet's sliding friction; ``yaw_rad`` its heading (W)."""

    entry_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
    walk_s: float = 0.8
    mass_scale: float = 1.0
    friction: float = 0.786
    yaw_rad: float = 0.0

    @classmethod
    def random(cls, rng: np.random.Generator) -> "SkillStart":
        """Entry speed up to 0.6 m/s forward or back, 0.3 m/s sideways, 0.5 rad/s turning; trunk
        mass ±15 %; foot friction 0.55–1.0; any heading."""
        return cls((float(rng.uniform(-0.4, 0.6)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(-0.5, 0.5))),
                   float(rng.uniform(0.5, 1.2)), float(rng.uniform(0.85, 1.15)), float(rng.uniform(0.55, 1.0)),
                   float(rng.uniform(-math.pi, math.pi)))


@dataclass(frozen=True)
class SkillOutcome:
    """What one skill did, from its start: ``trace`` rows (t s, forward m, left m in the start's
    heading frame, base height m, lowest foot height m, tilt rad) per control tick, through the
    skill and ``after_s`` of walking after it; ``fallen`` at any time; ``energy_j`` Σ|τ·q̇|·dt over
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


class SkillRig:
    """One Go2 on a flat floor to try skills on: walk in, play a skill, walk on (zero command)."""

    def __init__(self, go2_params=None, loco_params=None, policy=None):
        from aprebot_sim.go2 import Go2Params, add_ground, go2_spec
        from aprebot_sim.locomotion import Locomotion, LocomotionParams, WalkingPolicy

        spec = go2_spec(go2_params or Go2Params(body_hulls=False))
        add_ground(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.go2 = Go2(self.model)
        self.loco = Locomotion(self.model, self.go2, loco_params or LocomotionParams(),
                               policy or WalkingPolicy())
        self.player = SkillPlayer(self.model, self.go2)
        self._mass0 = float(self.model.body_mass[self.go2.base_body_id])
        self._fric0 = self.model.geom_friction[self.go2.foot_geom_ids, 0].copy()

    def walk(self, velocity: tuple[float, float, float], start: SkillStart = SkillStart(),
             seconds: float = 1.0) -> SkillOutcome:
        """The reference: from the same start, the walking policy asked for ``velocity`` (vx, vy
        m/s, ω rad/s, body) for ``seconds`` instead of a skill (same trace columns)."""
        return self.run(None, start, after_s=seconds, velocity=velocity)

    def run(self, command: SkillCommand | None, start: SkillStart = SkillStart(), after_s: float = 1.0,
            params=None, velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> SkillOutcome:
        m, d, g, loco = self.model, self.data, self.go2, self.loco
        m.body_mass[g.base_body_id] = self._mass0 * start.mass_scale
        m.geom_friction[g.foot_geom_ids, 0] = start.friction
        mujoco.mj_resetData(m, d)
        g.reset(d, yaw=start.yaw_rad)
        loco.reset()
        self.player.cancel()
        loco.set_command(*start.entry_cmd)
        n = loco.substeps
        for _ in range(int(round(start.walk_s / 0.02))):
            loco.step(d)
        p0 = g.base_position(d)
        yaw = g.base_yaw(d)
        c, s = math.cos(yaw), math.sin(yaw)
        if command is not None:
            self.player.start(command, 0.0, params)
            duration = self.player.plan.duration_s
        else:
            duration = 0.0
        rows, fallen, energy = [], False, 0.0
        t = 0.0
        if command is None:
            loco.set_command(*velocity)
        while t < duration + after_s - 1e-9:
            drove = self.player.drive(d, t, loco, velocity)
            mujoco.mj_step(m, d, nstep=n)
            t += 0.02
            if drove:
                energy += g.mechanical_power_w(d) * 0.02
            p = d.qpos[g.base_qpos_adr:g.base_qpos_adr + 3]
            dx, dy = p[0] - p0[0], p[1] - p0[1]
            foot = float(np.min(d.geom_xpos[g.foot_geom_ids, 2] - g.foot_radius_m))
            rows.append((t, c * dx + s * dy, -s * dx + c * dy, float(p[2]), foot, g.tilt_rad(d)))
            fallen = fallen or g.fallen(d)[0]
        m.body_mass[g.base_body_id] = self._mass0
        m.geom_friction[g.foot_geom_ids, 0] = self._fric0
        return SkillOutcome(np.array(rows), bool(fallen), float(energy), duration, float(p0[2]))
