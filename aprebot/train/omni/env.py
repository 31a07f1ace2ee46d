"""The Omni baseline's PPO environment: the reflex environment's Go2 and obstacles, seen as a
LiDAR point cloud, commanded in velocity every 40 ms.

It wraps :class:`aprebot.train.reflex.env.ReflexEnv` (the same MuJoCo Go2 with the walking
policy, balls, sticks, and here also walking people; the same domain randomisation of mass,
friction and joint damping; the same contact test) and replaces its one-plan-per-engagement
action with what an end-to-end policy does: every ``decision_ticks`` control ticks it reads the
point cloud history (:func:`aprebot.methods.omni_features.omni_observation`) and commands a
planar body velocity (the walking policy tracks it; no skills, no yaw: documented in docs/baselines.md).

**The LiDAR in training is a reduced pattern** (for the CPU budget; the evaluation uses the full
simulated MID-360): every 50 ms (20 Hz) ``rays`` directions drawn at random over the MID-360's
field of view (360° × −7°…52°) from the sensor's pose, intersected analytically with the obstacle
(a sphere, or a capsule as a chain of spheres), with 2 cm range noise; the points the runtime
would drop (below ``ground_cut_m`` above the floor) are dropped here too. Only the obstacle
returns points — there is nothing else in this world once the floor is cut.

**Episodes outlast the engagement.** The policy stays in control after the obstacle has passed
(:attr:`ReflexEnv.end_at_pass` off): the episode ends when the robot has been still (base speed
‖v‖ under ``settle_speed_m_s``, the missions' recovery speed) for ``settle_hold_s`` after the
pass, settled, or ``tail_s`` after it (after ``max_episode_s`` when it never passes), moving.
No environment stops the robot for it: a mission's ASR counts a trial won only when the robot
ends it still, and a policy that never had to stop by itself never does.

**No-threat episodes** (``distractor_fraction`` of them, ``distractor_s`` long): a person walking
past 1.2–3 m beside the robot, a person standing 1.2–5 m away, or a ball at rest on the floor
0.6–4 m away, in view all along. They end settled when the robot is still at the end.

Reward per decision: while a threat is coming, the reflex environment's composite terms (safe,
dir, ene, stab, rec), not scaled by the threat (``g_floor`` 1: an end-to-end policy has no T),
plus ``-cmd_cost·‖a‖²``. With no threat (a no-threat episode, or the obstacle passed) the
direction term is left out (no path needs leaving) and commanding motion costs
``still_cost·‖a‖²`` more. At the end of an episode not lost to a hit or a fall: the reflex
environment's safe and recovery rewards (3 and 1, weighed by λ) and ``+settle_bonus`` when it
ends settled, ``-settle_bonus`` when it ends moving.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from aprebot.core.transforms import quat_to_matrix, world_to_body
from aprebot.methods.omni_features import CloudHistory, N_ACTIONS, N_OBS, omni_observation
from aprebot.train.reflex.env import Engagement, ReflexEnv, sample_engagement
from aprebot.train.settings import OmniEnvSettings, ReflexEnvSettings

__all__ = ["OmniEnv", "sample_omni_engagement", "sample_distractor", "cast_rays", "DISTRACTOR_KINDS"]

ELEV_MIN_RAD, ELEV_MAX_RAD = math.radians(-7.0), math.radians(52.0)


def sample_omni_engagement(rng: np.random.Generator, base_xy: np.ndarray, yaw: float, rcfg: ReflexEnvSettings,
                           cfg: OmniEnvSettings, from_rad: float | None = None, kind: str | None = None) -> Engagement:
    """A ball, a stick (the reflex environment's, arriving 0.8–2 s out) or a person walking at
    0.8–2 m/s straight at the base (within ±0.3 m), arriving 1.5–3.5 s out, from any direction."""
    u = rng.random()
    kind = kind or ("ball" if u < cfg.ball_fraction else "stick" if u < cfg.ball_fraction + cfg.stick_fraction
                    else "human")
    if kind != "human":
        return sample_engagement(rng, base_xy, yaw, rcfg, kind=kind, ttc_s=rng.uniform(*cfg.ttc_range_s),
                                 from_rad=from_rad)
    az = yaw + (from_rad if from_rad is not None else rng.uniform(-math.pi, math.pi))
    t0 = rng.uniform(*cfg.human_ttc_range_s)
    speed = rng.uniform(0.8, 2.0)
    u_from = np.array([math.cos(az), math.sin(az)])
    side = np.array([-u_from[1], u_from[0]])
    aim = np.asarray(base_xy[:2], dtype=float) + rng.uniform(-0.3, 0.3) * side
    r = rng.uniform(0.2, 0.3)
    p0 = np.r_[aim + u_from * speed * t0, 0.9]
    return Engagement("human", r, p0, np.r_[-u_from * speed, 0.0], half_length_m=0.9 - r, t_arrive_s=t0,
                      aim_height_m=0.9)


DISTRACTOR_KINDS = ("walk_past", "standing", "ball_at_rest")


def sample_distractor(rng: np.random.Generator, base_xy: np.ndarray, yaw: float,
                      kind: str | None = None) -> Engagement:
    """No threat, in any direction, one of :data:`DISTRACTOR_KINDS` (equally often): a person
    walking past at 0.5–1.8 m/s with their path 1.2–3 m from the base, a person standing 1.2–5 m
    away, or a ball (radius 0.08–0.15 m) at rest on the floor 0.6–4 m away."""
    az = yaw + rng.uniform(-math.pi, math.pi)
    u_from = np.array([math.cos(az), math.sin(az)])
    side = np.array([-u_from[1], u_from[0]])
    base = np.asarray(base_xy[:2], dtype=float)
    kind = kind or DISTRACTOR_KINDS[int(rng.integers(len(DISTRACTOR_KINDS)))]
    if kind == "ball_at_rest":
        r = rng.uniform(0.08, 0.15)
        return Engagement("ball", r, np.r_[base + u_from * rng.uniform(0.6, 4.0), r], np.zeros(3), t_arrive_s=0.0,
                          aim_height_m=r)
    r = rng.uniform(0.2, 0.3)
    if kind == "walk_past":
        speed, t0 = rng.uniform(0.5, 1.8), rng.uniform(1.0, 2.5)
        aim = base + rng.choice([-1.0, 1.0]) * rng.uniform(1.2, 3.0) * side
        p0, v0 = np.r_[aim + u_from * speed * t0, 0.9], np.r_[-u_from * speed, 0.0]
    elif kind == "standing":
        p0, v0 = np.r_[base + u_from * rng.uniform(1.2, 5.0), 0.9], np.zeros(3)
        t0 = 0.0
    else:
        raise ValueError(f"distractor kind {kind!r}: not one of {', '.join(DISTRACTOR_KINDS)}")
    return Engagement("human", r, p0, v0, half_length_m=0.9 - r, t_arrive_s=t0, aim_height_m=0.9)


def _sphere_hits(origin: np.ndarray, dirs: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """(n,) distance along each unit ray to the nearest of the spheres (inf: no hit)."""
    oc = centres[None, :, :] - origin[None, None, :]
    b = np.einsum("nk,nmk->nm", dirs, oc)
    c2 = np.einsum("nmk,nmk->nm", oc, oc) - radius * radius
    disc = b * b - c2
    with np.errstate(invalid="ignore"):
        t = b - np.sqrt(np.where(disc >= 0, disc, np.nan))
    t = np.where((disc >= 0) & (t > 0), t, np.inf)
    return t.min(axis=1) if t.shape[1] else np.full(len(dirs), np.inf)


def cast_rays(origin: np.ndarray, dirs: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """Hit points (k, 3) m of the unit rays ``dirs`` from ``origin`` on the union of spheres
    ``centres`` (m, 3) of ``radius`` (a capsule is a chain of them): only rays inside the
    spheres' bounding cone are tested."""
    centre = centres.mean(axis=0)
    reach = float(np.max(np.linalg.norm(centres - centre, axis=1))) + radius
    oc = centre - origin
    dist = float(np.linalg.norm(oc))
    if dist <= reach:
        cand = np.arange(len(dirs))
    else:
        cos_cone = math.cos(math.asin(min(reach / dist, 1.0)))
        cand = np.flatnonzero(dirs @ (oc / dist) >= cos_cone)
    if not len(cand):
        return np.zeros((0, 3))
    t = _sphere_hits(origin, dirs[cand], centres, radius)
    ok = np.isfinite(t)
    return origin + dirs[cand[ok]] * t[ok, None]


class OmniEnv:
    """``reset(seed)`` → observation (N_OBS,); ``step(action)`` → (observation, reward, done,
    info) with ``info['engagement']`` at the end (hit, fallen, kind, ``settled``: it ended with the
    robot still, ``t_settle_s``: from the pass, or the start of a no-threat episode, to then)."""

    def __init__(self, cfg: OmniEnvSettings = OmniEnvSettings(), *, seed: int = 0,
                 reflex: ReflexEnvSettings | None = None):
        self.cfg = cfg
        # the reflex environment's settings (``reflex``, the config's: ReflexEnvSettings.from_config)
        # with this one's decisions and episodes, no threat scaling (g_floor 1) and no look-ahead
        rcfg = replace(reflex or ReflexEnvSettings(), decision_ticks=cfg.decision_ticks, g_floor=1.0,
                       max_episode_s=cfg.max_episode_s, randomise=cfg.randomise, lookahead_s=0.0)
        self.env = ReflexEnv(rcfg, seed=seed)
        self.env.end_at_pass = False  # the policy stays in control past the engagement
        self.env.tick_hook = self._on_tick
        self.history = CloudHistory(0.5)
        self.rng = np.random.default_rng(seed + 7)
        self.last_action = np.zeros(N_ACTIONS)
        self._next_frame_t = 0.0
        self.frames = 0
        self.distractor = False
        self.distractor_kind: str | None = None
        self._still_since: float | None = None

    @property
    def sim_s_total(self) -> float:
        return self.env.sim_s_total

    # -- the reduced LiDAR ----------------------------------------------------------------------

    def _obstacle_spheres(self, t: float) -> tuple[np.ndarray, float]:
        eng = self.env.eng
        p, _ = eng.state(t)
        if eng.kind == "ball":
            return p[None, :], eng.radius_m
        if eng.kind == "human":
            n = max(2, int(math.ceil(2 * eng.half_length_m / eng.radius_m)) + 1)
            z = np.linspace(-eng.half_length_m, eng.half_length_m, n)
            return p[None, :] + np.c_[np.zeros(n), np.zeros(n), z], eng.radius_m
        u = np.r_[self.env._poke_dir, 0.0]  # a stick: tip at p, trailing 2 half-lengths back
        n = max(2, int(math.ceil(2 * eng.half_length_m / eng.radius_m)) + 1)
        s = np.linspace(0.0, 2 * eng.half_length_m, n)
        return p[None, :] - s[:, None] * u[None, :], eng.radius_m

    def _scan(self, t: float) -> None:
        """One 20 Hz frame at obstacle time ``t`` from the sensor's current pose, into the history."""
        cfg, env = self.cfg, self.env
        d, g = env.data, env.go2
        base = g.base_position(d)
        rot = quat_to_matrix(g.base_quat(d))  # W ← B
        origin = base + rot @ np.asarray(cfg.lidar_mount_m, dtype=float)
        az = self.rng.uniform(-math.pi, math.pi, cfg.rays)
        el = self.rng.uniform(ELEV_MIN_RAD, ELEV_MAX_RAD, cfg.rays)
        dirs_l = np.c_[np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
        dirs = dirs_l @ rot.T
        centres, radius = self._obstacle_spheres(t)
        pts = cast_rays(origin, dirs, centres, radius)
        if len(pts) and cfg.range_noise_m > 0:
            ray = pts - origin
            rn = np.linalg.norm(ray, axis=1, keepdims=True)
            pts = origin + ray * (1 + self.rng.normal(0, cfg.range_noise_m, (len(pts), 1)) / np.maximum(rn, 1e-9))
        pts = pts[pts[:, 2] > cfg.ground_cut_m]
        self.history.add(t, pts)
        self.frames += 1

    def _on_tick(self) -> None:
        t = self.env.t
        if t + 1e-9 >= self._next_frame_t:
            self._scan(t)
            self._next_frame_t += 1.0 / self.cfg.lidar_rate_hz

    # -- episode --------------------------------------------------------------------------------

    def observe(self) -> np.ndarray:
        d, g = self.env.data, self.env.go2
        yaw = g.base_yaw(d)
        return omni_observation(self.history, g.base_position(d), yaw, world_to_body(g.base_velocity_world(d), yaw),
                                self.last_action)

    def reset(self, seed: int | None = None, engagement=None, distractor: str | None = None) -> np.ndarray:
        """A new episode: ``engagement(rng, base_xy, yaw, cfg) -> Engagement`` fixes the threat,
        ``distractor`` (one of :data:`DISTRACTOR_KINDS`) makes it a no-threat episode of that kind."""
        if seed is not None:
            self.rng = np.random.default_rng(seed + 7)
        cfg = self.cfg
        self.distractor = distractor is not None or (
            engagement is None and bool(self.rng.random() < cfg.distractor_fraction))
        if self.distractor:
            self.distractor_kind = distractor or DISTRACTOR_KINDS[int(self.rng.integers(len(DISTRACTOR_KINDS)))]
            make = lambda r, xy, yaw, c: sample_distractor(r, xy, yaw, self.distractor_kind)  # noqa: E731
        else:
            self.distractor_kind = None
            make = engagement or (lambda r, xy, yaw, c: sample_omni_engagement(r, xy, yaw, c, cfg))
        self.env.tick_hook = None  # the walk-in is before the engagement: no frames
        self.env.reset(seed, engagement=make)
        self.env.tick_hook = self._on_tick
        self.history.clear()
        self.last_action = np.zeros(N_ACTIONS)
        self._still_since = None
        period = 1.0 / cfg.lidar_rate_hz
        for k in range(4, -1, -1):  # 0.2 s of frames before t = 0 (the robot stood still)
            self._scan(-k * period)
        self._next_frame_t = period
        return self.observe()

    def _calm_since(self) -> float | None:
        """Since when (s) nothing threatens: 0 in a no-threat episode, the pass in a threat one."""
        return 0.0 if self.distractor else self.env.passed_at

    def step(self, action) -> tuple[np.ndarray, float, bool, dict]:
        cfg, env = self.cfg, self.env
        a = np.clip(np.nan_to_num(np.asarray(action, dtype=float).reshape(-1)[:N_ACTIONS]), -1.0, 1.0)
        self.last_action = a
        calm_before = self._calm_since() is not None
        _, reward, done, info = env.step_command(None, a * cfg.max_speed_m_s, beta_scaled=False)
        reward -= cfg.cmd_cost * float(a @ a)
        if calm_before:  # nothing to leave: no direction term, and moving costs
            reward -= info["terms"]["dir"] + cfg.still_cost * float(a @ a)
        speed = float(np.linalg.norm(env.go2.base_velocity_world(env.data)))
        still = speed < cfg.settle_speed_m_s
        if not still:
            self._still_since = None
        elif self._still_since is None:
            self._still_since = env.t
        calm = self._calm_since()
        settled = False
        if not done:
            if self.distractor:
                if env.t >= cfg.distractor_s - 1e-9:
                    done, settled = True, still
            elif calm is not None:
                held = still and env.t - max(self._still_since, calm) >= cfg.settle_hold_s - 1e-9
                if held or env.t >= calm + cfg.tail_s - 1e-9:
                    done, settled = True, held
            elif env.t >= cfg.max_episode_s + cfg.tail_s - 1e-9:  # it never passed
                done = True
            if done:  # not lost to a hit or a fall: the engagement's safe and recovery rewards
                lam = env.cfg.lambdas
                reward += lam[0] * 3.0 + lam[4] * 1.0 + (cfg.settle_bonus if settled else -cfg.settle_bonus)
        if done:
            info = dict(info)
            calm = self._calm_since()
            info["engagement"] = {"hit": env.hit, "fallen": env.fallen, "skills": [], "energy_j": env.energy_j,
                                  "t_clear_s": env.t_clear_s,
                                  "kind": "distractor" if self.distractor else env.eng.kind,
                                  "distractor": self.distractor_kind, "settled": bool(settled),
                                  "t_settle_s": (None if not settled or calm is None
                                                 else round(max(self._still_since - calm, 0.0), 3))}
        obs = np.zeros(N_OBS, dtype=np.float32) if done else self.observe()
        return obs, float(reward), bool(done), info
