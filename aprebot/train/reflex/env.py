"""The reflex's PPO environment: the MuJoCo Go2 with balls thrown and sticks poked at it.

One episode is one engagement, from the moment the reflex may act (the obstacle's time to
contact is 0.35–1.0 s) until the obstacle has passed and the robot has walked 0.5 s more (or it
was hit, or it fell). For PPO it is one decision per engagement (a contextual
bandit): on the first observation the policy makes a plan (:class:`ReflexPlan`: keep walking, or
a skill of :mod:`aprebot.core.skills` with an intensity and the time to contact at which it
starts), and :meth:`ReflexEnv.run_plan` plays it tick by tick exactly as the runtime's
:class:`aprebot.decision.reflex.learned.LearnedReflex` does: the analytic sidestep through the
walking policy, weighed by β as the tree's blend does, until the skill's moment (β ≥
``trigger_beta`` too, as the tree asks), then the skill, which owns the legs until it ends.
:meth:`ReflexEnv.step_command` is one control tick of that, for any policy (the dodge bench). The observation and the action are
:mod:`aprebot.decision.reflex.features`'s, the same functions the runtime policy calls.
:meth:`ReflexEnv.run_primitive` rolls out one motion of the oracle's reference set open loop
from the fork (the dodge bench's ceiling).

Obstacles (mocap, moved every physics substep near the robot): balls (radius 0.08–0.15 m,
3–8 m/s, from any direction, ballistic with floor bounces, aimed within ±0.25 m of the base at
0.08–0.5 m height) and sticks (a 1 m capsule poked horizontally at 1.5–3 m/s at 0.12–0.4 m
height, reaching 0.2 m past the base and pulled back). Domain randomisation (the paper's list): trunk mass
±15 %, foot friction 0.55–1.0, joint damping ×0.8–1.2, the observed obstacle state's noise
(position σ 0.02–0.10 m, velocity σ 0.1–0.5 m/s) and latency (0–0.08 s), and the entry gait
(walking at up to 0.6 m/s, any heading).

Reward, the paper's composite r = λ_safe·r_safe + λ_dir·r_dir + λ_ene·r_ene + λ_stab·r_stab +
λ_rec·r_rec, every term scaled by g(T) at the decision (floored at ``g_floor`` so that a hit
after a low-threat decision still counts):

- r_safe: −10 when the obstacle touches the robot's real-size body; +3 when it passes clear;
- r_dir: 2 × the distance (m) the base gained away from the obstacle's path during the step;
- r_ene: −0.002 × the joints' mechanical energy Σ|τ·q̇|·dt (J) of the step;
- r_stab: −0.5 × the mean tilt (rad) × the step's duration (s) / 0.1 s;
- r_rec: −10 on a fall; +1 when upright and walking at the end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from aprebot.robot.skill_tables import SkillCommand, SkillPlan
from aprebot.decision.reflex.analytic import AnalyticSidestepReflex
from aprebot.decision.reflex.base import ReflexObservation
from aprebot.decision.reflex.features import N_OBS, ReflexPlan, decode_action, reflex_features, resolve_skill
from aprebot.decision.threat import beta_schedule, closing_speed, threat_level, time_to_contact
from aprebot.core.messages import RobotState, Target
from aprebot.core.physics import CONTROL_PERIOD_S, GRAVITY_M_S2
from aprebot_sim.world.go2 import HULL_PREFIX, OBSTACLE_CONTACT_BIT, Go2, Go2Settings, add_ground, go2_spec
from aprebot_sim.world.locomotion import Locomotion, LocomotionSettings, WalkingPolicy
from aprebot_sim.world.skill_player import SkillPlayer
from aprebot.train.settings import ReflexEnvSettings

__all__ = ["ReflexEnv", "Engagement", "sample_engagement", "bare_physics_rtf"]

@dataclass
class Engagement:
    """One obstacle's motion: ``kind`` 'ball', 'stick' or 'human', in W. A ball: centre at ``p0``
    (m) and ``v0`` (m/s) at t = 0, ballistic, bouncing on the floor (restitution 0.6). A stick:
    its tip at ``p0`` moving at ``v0`` horizontally until ``t_stop_s``, then pulled back at
    −``v0``; the capsule trails the tip along its axis. A human (the Omni baseline's training
    only): an upright capsule of radius ``radius_m`` and half-length ``half_length_m``, centre at
    ``p0`` walking at a constant ``v0``."""

    kind: str
    radius_m: float
    p0: np.ndarray
    v0: np.ndarray
    t_stop_s: float = math.inf
    half_length_m: float = 0.5
    t_arrive_s: float = 0.6
    aim_height_m: float = 0.3

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Centre (ball) or tip (stick) position (3,) m and velocity (3,) m/s at ``t`` s."""
        if self.kind == "human":
            return self.p0 + self.v0 * t, self.v0.copy()
        if self.kind == "stick":  # poked, then pulled back at the same speed
            if t < self.t_stop_s:
                return self.p0 + self.v0 * t, self.v0.copy()
            return self.p0 + self.v0 * (2 * self.t_stop_s - t), -self.v0
        p, v, tt = self.p0.copy(), self.v0.copy(), t
        for _ in range(6):  # bounces
            # time until the ball's bottom touches the floor
            a, b, c = -0.5 * GRAVITY_M_S2, v[2], p[2] - self.radius_m
            disc = b * b - 4 * a * c
            t_hit = (-b - math.sqrt(max(disc, 0.0))) / (2 * a) if disc >= 0 else math.inf
            if t_hit <= 1e-9 and v[2] <= 0:
                t_hit = 0.0
            if t_hit >= tt:
                break
            p = p + v * t_hit + np.array([0.0, 0.0, -0.5 * GRAVITY_M_S2 * t_hit * t_hit])
            v = v + np.array([0.0, 0.0, -GRAVITY_M_S2 * t_hit])
            v[2] = abs(v[2]) * 0.6
            p[2] = self.radius_m
            tt -= t_hit
            if v[2] < 0.3:
                v[2] = 0.0
                return p + v * tt, v
        return (p + v * tt + np.array([0.0, 0.0, -0.5 * GRAVITY_M_S2 * tt * tt]),
                v + np.array([0.0, 0.0, -GRAVITY_M_S2 * tt]))


def sample_engagement(rng: np.random.Generator, base_xy: np.ndarray, yaw: float, cfg: ReflexEnvSettings,
                      *, kind: str | None = None, speed_m_s: float | None = None, from_rad: float | None = None,
                      height_m: float | None = None, offset_m: float | None = None,
                      ttc_s: float | None = None, radius_m: float | None = None,
                      vz_aim_m_s: float | None = None) -> Engagement:
    """A random ball or stick arriving at the base ``base_xy`` (W, m) ``ttc_s`` after t = 0;
    ``from_rad`` is the direction it comes from in the robot's body frame (0 ahead); a ball's
    vertical speed at the base is ``vz_aim_m_s`` (random in [−1.5, 0.5] m/s: arcs that fall or
    still rise through the robot; 0 = at its apex there). Any argument given fixes that part (the
    dodge bench's grid)."""
    kind = kind or ("ball" if rng.random() < cfg.ball_fraction else "stick")
    az = yaw + (from_rad if from_rad is not None else rng.uniform(-math.pi, math.pi))
    t0 = ttc_s if ttc_s is not None else rng.uniform(*cfg.ttc_range_s)
    off = offset_m if offset_m is not None else rng.uniform(-0.25, 0.25)
    u_from = np.array([math.cos(az), math.sin(az)])  # from the robot towards where it comes from
    side = np.array([-u_from[1], u_from[0]])
    aim_xy = np.asarray(base_xy[:2], dtype=float) + off * side
    if kind == "ball":
        r = radius_m if radius_m is not None else rng.uniform(0.08, 0.15)
        speed = speed_m_s if speed_m_s is not None else rng.uniform(3.0, 8.0)
        h = height_m if height_m is not None else rng.uniform(0.08, 0.5)
        h = max(h, r)
        vz_aim = vz_aim_m_s if vz_aim_m_s is not None else rng.uniform(-1.5, 0.5)
        z0 = h - vz_aim * t0 - 0.5 * GRAVITY_M_S2 * t0 * t0
        if z0 < r + 0.05:  # a throw from too low: it arrives still rising
            vz_aim = (h - (r + 0.05) - 0.5 * GRAVITY_M_S2 * t0 * t0) / t0
            z0 = h - vz_aim * t0 - 0.5 * GRAVITY_M_S2 * t0 * t0
        vz0 = vz_aim + GRAVITY_M_S2 * t0
        p0 = np.r_[aim_xy + u_from * speed * t0, z0]
        v0 = np.r_[-u_from * speed, vz0]
        return Engagement("ball", r, p0, v0, t_arrive_s=t0, aim_height_m=h)
    speed = speed_m_s if speed_m_s is not None else rng.uniform(1.5, 3.0)
    h = height_m if height_m is not None else rng.uniform(0.12, 0.4)
    # the tip arrives at the aim point (beside the base's centre) at t0 and stops 0.2 m past it
    p0 = np.r_[aim_xy + u_from * speed * t0, h]
    v0 = np.r_[-u_from * speed, 0.0]
    return Engagement("stick", 0.03, p0, v0, t_stop_s=t0 + 0.2 / speed, t_arrive_s=t0, aim_height_m=h)


def _model(params: Go2Settings) -> mujoco.MjModel:
    spec = go2_spec(params)
    add_ground(spec)
    for name, gtype, size in (("ball", mujoco.mjtGeom.mjGEOM_SPHERE, [0.1, 0, 0]),
                              ("stick", mujoco.mjtGeom.mjGEOM_CAPSULE, [0.03, 0.5, 0]),
                              ("human", mujoco.mjtGeom.mjGEOM_CAPSULE, [0.25, 0.6, 0])):
        body = spec.worldbody.add_body(name=name, mocap=True, pos=[0.0, 0.0, -5.0])
        body.add_geom(name=name, type=gtype, size=size, contype=OBSTACLE_CONTACT_BIT, conaffinity=1,
                      rgba=[0.9, 0.5, 0.1, 1.0])
    return spec.compile()


class ReflexEnv:
    """One Go2 and one obstacle; ``reset(seed)`` → observation, ``step(action)`` → (observation,
    reward, done, info) with ``info['terms']`` the reward terms and ``info['sim_s']`` the time the
    step simulated. Gymnasium-compatible through :class:`aprebot.train.reflex.ppo.GymReflexEnv`."""

    def __init__(self, cfg: ReflexEnvSettings = ReflexEnvSettings(), *, seed: int = 0,
                 policy: WalkingPolicy | None = None, track_clear: bool = False):
        self.cfg = cfg
        self.track_clear = track_clear
        self.model = _model(Go2Settings())
        self.data = mujoco.MjData(self.model)
        self.go2 = Go2(self.model)
        self.loco = Locomotion(self.model, self.go2, LocomotionSettings(), policy or WalkingPolicy())
        self.player = SkillPlayer(self.model, self.go2)
        self.analytic = AnalyticSidestepReflex(cfg.reflex_speed_m_s, cfg.away_fraction)
        m = self.model
        self._mocaps = {k: int(m.body(k).mocapid[0]) for k in ("ball", "stick", "human")}
        self._geoms = {k: int(m.geom(k).id) for k in ("ball", "stick", "human")}
        #: called after every control tick (the Omni environment's LiDAR samples there)
        self.tick_hook = None
        #: True: an episode ends once the obstacle has passed (or at ``max_episode_s``), the robot
        #: walked to a stop 0.5 s by the environment. False (the Omni environment): it never ends
        #: there; ``passed_at`` (s) records the pass and the caller ends the episode.
        self.end_at_pass = True
        self._robot_geom = np.zeros(m.ngeom, dtype=bool)
        self._robot_geom[sorted(self.go2.robot_geom_ids)] = True
        self._hulls = [g for g in range(m.ngeom) if m.geom(g).name.startswith(HULL_PREFIX)]
        self._mass0 = float(m.body_mass[self.go2.base_body_id])
        self._damp0 = m.dof_damping[self.go2.dof_adr].copy()
        self._fric0 = m.geom_friction[self.go2.foot_geom_ids, 0].copy()
        self.rng = np.random.default_rng(seed)
        self.sim_s_total = 0.0
        self.eng: Engagement | None = None
        self.t = 0.0

    # -- episode ------------------------------------------------------------------------------

    def reset(self, seed: int | None = None, engagement=None) -> np.ndarray:
        """A new engagement (``engagement(rng, base_xy, yaw, cfg) -> Engagement`` fixes it)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        rng, m, d, g, cfg = self.rng, self.model, self.data, self.go2, self.cfg
        rand = cfg.randomise
        m.body_mass[g.base_body_id] = self._mass0 * (rng.uniform(0.85, 1.15) if rand else 1.0)
        m.geom_friction[g.foot_geom_ids, 0] = rng.uniform(0.55, 1.0) if rand else self._fric0
        m.dof_damping[g.dof_adr] = self._damp0 * (rng.uniform(0.8, 1.2) if rand else 1.0)
        self.noise_p = rng.uniform(0.02, 0.10) if rand else 0.0
        self.noise_v = rng.uniform(0.1, 0.5) if rand else 0.0
        self.latency_s = rng.uniform(0.0, 0.08) if rand else 0.0
        mujoco.mj_resetData(m, d)
        g.reset(d, yaw=rng.uniform(-math.pi, math.pi))
        self.loco.reset()
        self.player.cancel()
        entry = (rng.uniform(-0.3, 0.6), rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.4)) if rand else (0.0, 0.0, 0.0)
        self.loco.set_command(*entry)
        d.mocap_pos[list(self._mocaps.values())] = [0.0, 0.0, -5.0]
        walk_in = int(rng.integers(10, 20))
        for _ in range(walk_in):
            self.loco.step(d)
        self.sim_s_total += walk_in * CONTROL_PERIOD_S
        self.loco.set_command(0.0, 0.0, 0.0)
        base = g.base_position(d)
        make = engagement or (lambda r, xy, yaw, c: sample_engagement(r, xy, yaw, c))
        self.eng = make(rng, base[:2], g.base_yaw(d), cfg)
        self._mocap, self._geom = self._mocaps[self.eng.kind], self._geoms[self.eng.kind]
        self._poke_dir = self.eng.v0[:2] / max(float(np.linalg.norm(self.eng.v0[:2])), 1e-9)
        m.geom_size[self._geom, 0] = self.eng.radius_m
        if self.eng.kind == "human":
            m.geom_size[self._geom, 1] = self.eng.half_length_m
        self.t = 0.0
        self._place(0.0)
        mujoco.mj_forward(m, d)
        self.hit = False
        self.fallen = False
        self.passed_at = None
        self.start_xy = base[:2].copy()
        self._path_dir = -self.eng.v0[:2] / max(np.linalg.norm(self.eng.v0[:2]), 1e-9)  # towards its origin
        self.skills_used: list[str] = []
        self.energy_j = 0.0
        self.t_clear_s = None
        return self.observe()

    def _place(self, t: float) -> None:
        p, v = self.eng.state(t)
        d = self.data
        if self.eng.kind == "stick":
            u = self._poke_dir
            d.mocap_pos[self._mocap] = p - np.r_[u, 0.0] * self.eng.half_length_m
            # capsule axis (z) along the motion
            yaw = math.atan2(u[1], u[0])
            q = np.zeros(4)
            mujoco.mju_euler2Quat(q, np.array([0.0, math.pi / 2, yaw]), "xyz")
            d.mocap_quat[self._mocap] = q
        else:
            d.mocap_pos[self._mocap] = p

    # -- observation --------------------------------------------------------------------------

    def threat_of(self, rp, rv, op, ov, radius) -> tuple[float, float, float]:
        """(T, β, TTC) of an obstacle at ``op``/``ov`` seen from the robot at ``rp``/``rv`` (W)."""
        c = self.cfg
        dp = np.asarray(op) - np.asarray(rp)
        dist = float(np.linalg.norm(dp))  # as aprebot.decision.threat.assess: reference point to base
        closing = float(closing_speed(dp, np.asarray(ov) - np.asarray(rv)))
        t = float(threat_level(np.array(dist), np.array(closing), c.threat_alpha, c.threat_gamma,
                               c.threat_r_safe_m, c.threat_epsilon_m))
        return t, beta_schedule(t, c.beta_low, c.beta_high), float(time_to_contact(dist, closing, c.ttc_epsilon_m_s))

    def observed(self) -> tuple[RobotState, Target, float]:
        """What the runtime's tree would see: the robot's state and the target (noisy, late)."""
        d, g = self.data, self.go2
        rp, rv, yaw = g.base_position(d), g.base_velocity_world(d), g.base_yaw(d)
        # the track as perceived latency_s ago, predicted lookahead_s past that, not past its
        # closest approach to the robot
        t_seen = max(self.t - self.latency_s, 0.0)
        p_seen, v_seen = self.eng.state(t_seen)
        rel, vh = p_seen[:2] - rp[:2], v_seen[:2]
        t_ca = t_seen + max(0.0, -float(rel @ vh) / max(float(vh @ vh), 1e-9))
        op, ov = self.eng.state(min(t_seen + self.cfg.lookahead_s, max(t_ca, t_seen)))
        noise_p = self.rng.normal(0.0, self.noise_p, 3) if self.noise_p else 0.0
        noise_v = self.rng.normal(0.0, self.noise_v, 3) if self.noise_v else 0.0
        op, ov = op + noise_p, ov + noise_v
        threat, beta, ttc = self.threat_of(rp, rv, op, ov, self.eng.radius_m)
        dist = float(np.linalg.norm(op[:2] - rp[:2]))
        # p_now, v_now: the track as perceived (latency_s old), before the forward prediction
        target = Target(1, op, ov, self.eng.radius_m, self.eng.kind, True, threat, threat, threat, ttc,
                        math.atan2(op[1] - rp[1], op[0] - rp[0]), dist, p_now=p_seen + noise_p,
                        v_now=v_seen + noise_v)
        return RobotState(rp, rv, yaw), target, beta

    def observe(self) -> np.ndarray:
        robot, target, beta = self.observed()
        self._last = (robot, target, beta)
        return reflex_features(robot.p, robot.v, robot.yaw, target.p, target.v, target.r, target.threat, beta,
                               target.ttc_s)

    # -- stepping -----------------------------------------------------------------------------

    def _tick(self) -> None:
        """One control tick: obstacle every substep, physics, contacts, energy, clearance."""
        m, d, g = self.model, self.data, self.go2
        n = self.loco.substeps
        base = d.qpos[g.base_qpos_adr:g.base_qpos_adr + 3]
        p_now, _ = self.eng.state(self.t)
        near = float(np.linalg.norm(p_now - base)) < 1.6
        energy = 0.0
        if near:
            for k in range(n):
                self._place(self.t + (k + 1) * CONTROL_PERIOD_S / n)
                mujoco.mj_step(m, d)
                energy += g.mechanical_power_w(d)
                if d.ncon and not self.hit:
                    self.hit = self._touching()
            energy *= m.opt.timestep
        else:
            self._place(self.t + CONTROL_PERIOD_S)
            mujoco.mj_step(m, d, nstep=n)
            energy = g.mechanical_power_w(d) * CONTROL_PERIOD_S
        self.t += CONTROL_PERIOD_S
        self.sim_s_total += CONTROL_PERIOD_S
        self.energy_j += energy
        self._tick_energy += energy
        self._tilt_sum += g.tilt_rad(d)
        self._ticks += 1
        if not self.fallen and g.fallen(d)[0]:
            self.fallen = True
        if self.tick_hook is not None:
            self.tick_hook()

    def _touching(self) -> bool:
        """Whether the obstacle's geom touches a robot geom in the current contacts."""
        d = self.data
        n = d.ncon
        g = d.contact.geom[:n]
        hit = ((g[:, 0] == self._geom) & self._robot_geom[g[:, 1]]) | ((g[:, 1] == self._geom) & self._robot_geom[g[:, 0]])
        return bool((hit & (d.contact.dist[:n] <= 0.0)).any())

    def _path_offset(self) -> float:
        """Distance (m) of the base from the obstacle's path line (horizontal)."""
        base = self.data.qpos[self.go2.base_qpos_adr:self.go2.base_qpos_adr + 2]
        rel = base - self.eng.p0[:2]
        u = self._path_dir
        return abs(rel[0] * u[1] - rel[1] * u[0])

    def _passed(self) -> bool:
        """The obstacle's closest approach to the base is behind it."""
        p, v = self.eng.state(self.t)
        base = self.data.qpos[self.go2.base_qpos_adr:self.go2.base_qpos_adr + 3]
        rel = p - base
        moving = np.linalg.norm(v[:2]) > 0.05
        if self.eng.kind == "stick":
            return self.t > self.eng.t_stop_s + 0.1
        return moving and float(rel[:2] @ v[:2]) > 0.0 and self.t > 0.1

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        """The whole engagement from one raw policy action (:func:`decode_action`'s plan), made on
        the observation :meth:`reset` returned: always done."""
        return self.run_plan(decode_action(action))

    def run_plan(self, plan: ReflexPlan) -> tuple[np.ndarray, float, bool, dict]:
        """Play ``plan`` to the engagement's end as :class:`LearnedReflex` does at run time: walk
        the analytic sidestep (weighed by β) each tick until the target's time to contact, as
        observed, is at most ``plan.start_ttc_s`` with β ≥ the trigger, then the skill (once).
        Returns the terminal observation, the summed reward, True, and the summed terms."""
        total, terms, started, done, info = 0.0, {}, False, False, {}
        while not done:
            robot, target, beta = self._last
            skill = None
            if (plan.skill is not None and not started and beta >= self.cfg.trigger_beta
                    and target.ttc_s <= plan.start_ttc_s):
                skill, started = plan.skill, True
            v = self.analytic.act(ReflexObservation(self.t, robot, target, beta)).v_body
            if skill is not None:
                skill = resolve_skill(skill, float(v[1]))
            _, r, done, info = self.step_command(skill, v)
            total += r
            for k, x in info["terms"].items():
                terms[k] = terms.get(k, 0.0) + x
        info = {**info, "terms": terms, "skill": plan.skill.name if plan.skill else None}
        return np.zeros(N_OBS, dtype=np.float32), total, True, info

    def step_command(self, skill: SkillCommand | None, v_body, *, beta_scaled: bool = True
                     ) -> tuple[np.ndarray, float, bool, dict]:
        """One decision as the runtime makes it: start ``skill`` (when β ≥ the trigger), else walk
        at β·``v_body`` (m/s, body; ``beta_scaled`` False: at ``v_body`` itself, as an end-to-end
        policy commands it) for ``decision_ticks``."""
        cfg = self.cfg
        robot, target, beta = self._last
        if skill is not None and beta < cfg.trigger_beta:
            skill = None  # the tree asks for a skill only past the trigger
        g_t = max(beta, cfg.g_floor)
        off0 = self._path_offset()
        self._tick_energy, self._tilt_sum, self._ticks = 0.0, 0.0, 0
        t_start = self.t
        if skill is not None:
            self.skills_used.append(skill.name)
            self.player.start(skill, self.t)
            while self.player.update(self.data, self.t) and not self.hit:
                self._tick()
                self._note_clear()
            self.player.cancel()
            self.loco.reset()
        else:
            v = (beta if beta_scaled else 1.0) * np.asarray(v_body, dtype=float)
            self.loco.set_command(float(v[0]), float(v[1]), 0.0)
            for _ in range(cfg.decision_ticks):
                self.loco.update(self.data)
                self._tick()
                self._note_clear()
                if self.hit or self.fallen:
                    break
        done = False
        r_safe = r_rec = 0.0
        if self.hit:
            r_safe, done = -10.0, True
        elif self.fallen:
            r_rec, done = -10.0, True
        elif not self.end_at_pass:
            if self.passed_at is None and self._passed():
                self.passed_at = self.t  # the caller (the Omni environment) decides when it ends
        elif self._passed() or self.t >= cfg.max_episode_s:
            # the engagement is over: walk 0.5 s more to see the robot recover
            self.loco.set_command(0.0, 0.0, 0.0)
            for _ in range(25):
                self.loco.update(self.data)
                self._tick()
            r_safe = -10.0 if self.hit else 3.0
            r_rec = -10.0 if self.fallen else 1.0
            done = True
        r_dir = 2.0 * (self._path_offset() - off0)
        r_ene = -0.002 * self._tick_energy
        dur = self.t - t_start
        r_stab = -0.5 * (self._tilt_sum / max(self._ticks, 1)) * dur / 0.1
        lam = cfg.lambdas
        terms = {"safe": lam[0] * g_t * r_safe, "dir": lam[1] * g_t * r_dir, "ene": lam[2] * g_t * r_ene,
                 "stab": lam[3] * g_t * r_stab, "rec": lam[4] * g_t * r_rec}
        reward = float(sum(terms.values()))
        info = {"terms": terms, "sim_s": dur, "skill": skill.name if skill else None}
        if done:
            info["engagement"] = {"hit": self.hit, "fallen": self.fallen, "skills": list(self.skills_used),
                               "energy_j": self.energy_j,
                               "t_clear_s": self.t_clear_s, "kind": self.eng.kind}
            obs = np.zeros(N_OBS, dtype=np.float32)
        else:
            obs = self.observe()
        return obs, reward, done, info

    def _note_clear(self) -> None:
        """With ``track_clear``: the first time (s) the robot's real-size body, where it stands,
        is out of the obstacle's swept volume (its geometry along its future path until it has
        passed, sampled every 20 ms): no contact could happen if the robot froze there."""
        if not self.track_clear or self.t_clear_s is not None:
            return
        if self.swept_clearance_m() > 0.0:
            self.t_clear_s = self.t

    def swept_clearance_m(self, horizon_s: float = 1.2) -> float:
        """The least distance (m, 0 when overlapping) between the robot's body hulls now and the
        obstacle at its future positions over ``horizon_s``."""
        m, d, gid = self.model, self.data, self._geom
        pos0, mat0 = d.geom_xpos[gid].copy(), d.geom_xmat[gid].copy()
        best = 1.0
        try:
            for k in range(int(horizon_s / CONTROL_PERIOD_S)):
                t = self.t + k * CONTROL_PERIOD_S
                p, v = self.eng.state(t)
                if self.eng.kind == "stick":
                    if t > 2 * self.eng.t_stop_s:
                        break
                    p = p - np.r_[self._poke_dir, 0.0] * self.eng.half_length_m
                elif k and float((p[:2] - d.qpos[self.go2.base_qpos_adr:self.go2.base_qpos_adr + 2]) @ v[:2]) > 0.5:
                    break  # well past
                d.geom_xpos[gid] = p
                for h in self._hulls:
                    best = min(best, mujoco.mj_geomDistance(m, d, gid, h, 1.0, None))
                if best <= 0.0:
                    return 0.0
        finally:
            d.geom_xpos[gid], d.geom_xmat[gid] = pos0, mat0
        return max(best, 0.0)

    # -- reference motions (the dodge bench's ceiling) -----------------------------------------

    def play_plan(self, plan: SkillPlan) -> None:
        """Play the frozen skill ``plan`` (its table as given, not rebuilt from the skill library)
        from now until it ends or the robot is hit or falls; the walking policy then stands
        (zero command), its memory reset."""
        self.skills_used.append(plan.command.name)
        self.player.start_plan(plan, self.t)
        while self.player.update(self.data, self.t) and not (self.hit or self.fallen):
            self._tick()
        self.player.cancel()
        self.loco.reset()
        self.loco.set_command(0.0, 0.0, 0.0)

    def run_primitive(self, primitive, recover_s: float = 0.5) -> dict:
        """Roll out one reference motion (:class:`aprebot_sim.oracle.primitives.Primitive`) from the
        current state, taken as the fork (call right after :meth:`reset`), open loop, no noise:

        - ``skill``: the walking policy keeps the command it has for ``offset_s``, then the
          frozen ``plan`` (:meth:`play_plan`), then it stands;
        - ``walk``: ``v_body`` (vx, vy) m/s body, unscaled, held to the end;
        - ``stand``: a zero command from the fork on.

        The rollout stops at the first hit or fall; otherwise it runs until the obstacle has
        passed (or ``max_episode_s``) and any skill has ended, then ``recover_s`` more on the same
        command. Returns ``{"hit", "fallen", "sim_s"}``; observations and rewards are not kept.
        """
        if primitive.kind not in ("skill", "walk", "stand"):
            raise ValueError(f"unknown primitive kind {primitive.kind!r} (expected skill, walk or stand)")
        self._tick_energy, self._tilt_sum, self._ticks = 0.0, 0.0, 0
        t0, stop = self.t, lambda: self.hit or self.fallen

        def walk(ticks: int) -> None:
            for _ in range(ticks):
                if stop():
                    return
                self.loco.update(self.data)
                self._tick()

        if primitive.kind == "walk":
            self.loco.set_command(float(primitive.v_body[0]), float(primitive.v_body[1]), 0.0)
        elif primitive.kind == "stand":
            self.loco.set_command(0.0, 0.0, 0.0)
        else:
            walk(int(round(primitive.offset_s / CONTROL_PERIOD_S)))
            if not stop():
                self.play_plan(primitive.plan)
        while not stop() and not self._passed() and self.t < self.cfg.max_episode_s:
            walk(1)
        walk(int(round(recover_s / CONTROL_PERIOD_S)))
        return {"hit": bool(self.hit), "fallen": bool(self.fallen), "sim_s": self.t - t0}


def bare_physics_rtf(seconds: float = 2.0) -> float:
    """Real-time factor of the bare physics of the same model (the Go2 holding its pose with the
    servos in MuJoCo, one ``mj_step(nstep=8)`` per tick, no Python per step): the ceiling."""
    import time

    m = _model(Go2Settings())
    d = mujoco.MjData(m)
    g = Go2(m)
    g.reset(d)
    n = int(round(CONTROL_PERIOD_S / m.opt.timestep))
    ticks = int(seconds / CONTROL_PERIOD_S)
    t0 = time.perf_counter()
    for _ in range(ticks):
        mujoco.mj_step(m, d, nstep=n)
    return ticks * CONTROL_PERIOD_S / (time.perf_counter() - t0)
