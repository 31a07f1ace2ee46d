"""The MuJoCo world of one trial: the Go2, its sensor mounts, the obstacles and the clutter.

:func:`build_world` compiles a scene from a sampled :class:`aprebot_sim.scenarios.catalog.Trial`:

- the Go2 (:mod:`aprebot_sim.world.go2`) with a ``lidar`` site and an ``rgbd`` camera on its base, placed
  from the config's mounts (body frame);
- every moving obstacle as a mocap body (scripted obstacles are mocap: free thin bodies pushed
  hard go unstable), collision enabled so that a hit is a real contact;
- static clutter as world geoms.

The compiled model of a scene is cached per process (the last :data:`MODEL_CACHE_SIZE` scenes,
keyed by the Go2's package data and settings, the sensor mounts, the offscreen size and every
obstacle's geometry and start pose): a trial built again gets a copy of it, the same model bit
for bit, without compiling.

Obstacle geoms carry contype :data:`aprebot_sim.world.go2.OBSTACLE_CONTACT_BIT` (they meet the Go2's
real-size body hulls) and conaffinity 1 (they meet its collision primitives too, which lie
almost wholly inside the hulls).

:class:`World` advances it one 20 ms control tick at a time, moving the mocap obstacles every
physics substep (interpolated between their analytic states at the tick's ends), and
accumulates, over the substeps, the contacts between robot and obstacles and the mechanical
energy Σ|τ·q̇|·dt of the joints. :meth:`World.body_clearance_m` measures how far each obstacle
is from the robot's real-size body.
"""

from __future__ import annotations

import copy
import math
from collections import OrderedDict

import mujoco
import numpy as np

from aprebot.core.frames import SensorRig
from aprebot_sim.world.assets import go2_xml_path
from aprebot_sim.world.go2 import (BASE_BODY, HULL_PREFIX, OBSTACLE_CONTACT_BIT, Go2, Go2Settings, add_ground, go2_spec,
                                   package_stamp)

__all__ = ["World", "build_world", "scene_key", "LIDAR_SITE", "RGBD_CAMERA", "OBSTACLE_PREFIX", "CLEARANCE_RANGE_M",
           "MODEL_CACHE_SIZE"]

LIDAR_SITE = "lidar"
RGBD_CAMERA = "rgbd"
OBSTACLE_PREFIX = "obstacle_"
_GEOM_TYPES = {"sphere": mujoco.mjtGeom.mjGEOM_SPHERE, "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
               "box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER}
#: Obstacle geoms collide with the robot only: its body hulls (conaffinity OBSTACLE_CONTACT_BIT)
#: and its primitives (contype 1); the floor and the world's static bodies are never tested
#: against mocap or static bodies.
_OBSTACLE_CONTYPE, _OBSTACLE_CONAFFINITY = OBSTACLE_CONTACT_BIT, 1
#: :meth:`World.body_clearance_m` measures distances up to this (m); farther reads as this.
CLEARANCE_RANGE_M = 2.0
#: How many compiled scenes :func:`build_world` keeps (a Go2 scene is ~2 MB).
MODEL_CACHE_SIZE = 8
_MODEL_CACHE: OrderedDict = OrderedDict()


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _floats(values) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(values, dtype=float).reshape(-1))


def scene_key(trial, rig: SensorRig, offscreen_wh: tuple[int, int], go2_params: Go2Settings) -> tuple:
    """What the compiled model of ``trial`` depends on (the key of :func:`build_world`'s cache):
    the Go2 model's package data (:func:`aprebot_sim.world.go2.package_stamp`) and settings, the
    LiDAR and camera mounts and intrinsics, the offscreen size, and per obstacle its id,
    whether it moves, its pose at t = 0 and its geoms."""
    path = str(go2_xml_path())
    mounts = (_floats(rig.body_from_lidar.t), _floats(rig.body_from_lidar.R), _floats(rig.body_from_camera.t),
              _floats(rig.body_from_camera.R), float(rig.intrinsics.vfov_rad), int(rig.intrinsics.width),
              int(rig.intrinsics.height))
    obstacles = tuple((ob.id, bool(ob.dynamic), _floats(ob.state(0.0)[0]), _floats(ob.quat(0.0)),
                       tuple((g.type, _floats(g.size), _floats(g.pos), _floats(g.quat), _floats(g.rgba))
                             for g in ob.shape))
                      for ob in trial.obstacles)
    return (path, package_stamp(path), go2_params, mounts, (int(offscreen_wh[0]), int(offscreen_wh[1])), obstacles)


def build_world(trial, rig: SensorRig, *, offscreen_wh: tuple[int, int] = (640, 480),
                go2_params: Go2Settings = Go2Settings()) -> tuple[mujoco.MjModel, list]:
    """The compiled model of ``trial`` (a model of its own: a copy of the cached one when this
    scene was built before, see :func:`scene_key`) and the obstacles, in model order (mocap ids
    follow it)."""
    key = scene_key(trial, rig, offscreen_wh, go2_params)
    model = _MODEL_CACHE.get(key)
    if model is None:
        model = _compile_world(trial, rig, offscreen_wh, go2_params)
        _MODEL_CACHE[key] = model
        while len(_MODEL_CACHE) > MODEL_CACHE_SIZE:
            _MODEL_CACHE.popitem(last=False)
    else:
        _MODEL_CACHE.move_to_end(key)
    return copy.copy(model), list(trial.obstacles)


def _compile_world(trial, rig: SensorRig, offscreen_wh: tuple[int, int], go2_params: Go2Settings) -> mujoco.MjModel:
    spec = go2_spec(go2_params)
    add_ground(spec)
    base = spec.body(BASE_BODY)
    base.add_site(name=LIDAR_SITE, pos=rig.body_from_lidar.t.tolist(),
                  quat=_mat_to_quat(rig.body_from_lidar.R).tolist(), size=[0.03, 0.03, 0.03],
                  rgba=[0.1, 0.1, 0.1, 0.0])
    # MuJoCo cameras look along −z with +y up; the rig's optical frame has +z forward, +y down.
    R_mj = rig.body_from_camera.R @ np.diag([1.0, -1.0, -1.0])
    base.add_camera(name=RGBD_CAMERA, pos=rig.body_from_camera.t.tolist(), quat=_mat_to_quat(R_mj).tolist(),
                    fovy=math.degrees(rig.intrinsics.vfov_rad))
    obstacles = list(trial.obstacles)
    for ob in obstacles:
        p0 = np.asarray(ob.state(0.0)[0], dtype=float)
        q0 = np.asarray(ob.quat(0.0), dtype=float)
        if ob.dynamic:
            body = spec.worldbody.add_body(name=f"{OBSTACLE_PREFIX}{ob.id}", mocap=True, pos=p0.tolist(),
                                           quat=q0.tolist())
        else:
            body = spec.worldbody.add_body(name=f"{OBSTACLE_PREFIX}{ob.id}", pos=p0.tolist(), quat=q0.tolist())
        for k, g in enumerate(ob.shape):
            size = list(g.size) + [0.0] * (3 - len(g.size))
            body.add_geom(name=f"{OBSTACLE_PREFIX}{ob.id}_{k}", type=_GEOM_TYPES[g.type], size=size,
                          pos=list(g.pos), quat=list(g.quat), rgba=list(g.rgba), contype=_OBSTACLE_CONTYPE,
                          conaffinity=_OBSTACLE_CONAFFINITY, group=0)
    vis = spec.visual
    vis.global_.offwidth = max(int(offscreen_wh[0]), rig.intrinsics.width)
    vis.global_.offheight = max(int(offscreen_wh[1]), rig.intrinsics.height)
    vis.quality.shadowsize = 0
    vis.quality.offsamples = 0
    spec.stat.extent = 2.0  # znear = 0.01 × extent = 2 cm: close obstacles are not clipped
    vis.map.znear = 0.01
    vis.map.zfar = 50.0
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ValueError(f"scenario {trial.scenario!r} (seed {trial.seed}) does not compile: {exc}") from None
    return model


def _extent_m(obstacle) -> float:
    """The farthest any geom of ``obstacle`` reaches from its reference point (m)."""
    reach = 0.0
    for g in obstacle.shape:
        r = float(np.linalg.norm(g.pos)) + (sum(x * x for x in g.size) ** 0.5)
        reach = max(reach, r)
    return reach


def _point_geom_distance(m: mujoco.MjModel, d: mujoco.MjData, g: int, points: np.ndarray) -> np.ndarray:
    """(n,) m: distance from each point (n, 3) (W) to geom ``g``'s solid (0 inside): exact for a
    sphere, capsule or box (the obstacles' types), its bounding sphere's for any other type."""
    q = (points - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)  # in the geom's frame
    size, kind = m.geom_size[g], int(m.geom_type[g])
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return np.maximum(np.sqrt((q ** 2).sum(axis=1)) - size[0], 0.0)
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        q = q.copy()
        q[:, 2] -= np.clip(q[:, 2], -size[1], size[1])
        return np.maximum(np.sqrt((q ** 2).sum(axis=1)) - size[0], 0.0)
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return np.sqrt((np.maximum(np.abs(q) - size, 0.0) ** 2).sum(axis=1))
    return np.maximum(np.sqrt((q ** 2).sum(axis=1)) - m.geom_rbound[g], 0.0)


class World:
    """A compiled trial world stepped in control ticks of ``substeps`` × ``model.opt.timestep`` s."""

    def __init__(self, model: mujoco.MjModel, obstacles: list, substeps: int):
        self.model = model
        self.data = mujoco.MjData(model)
        self.go2 = Go2(model)
        self.obstacles = obstacles
        self.substeps = int(substeps)
        self.dt_s = self.substeps * float(model.opt.timestep)
        self.t_s = 0.0  # trial (obstacle script) time
        #: Every obstacle's reference point (M, 3) m and velocity (M, 3) m/s in W at ``t_s``,
        #: evaluated once per tick for the physics, the ground truth and the oracle alike.
        self.obstacle_p, self.obstacle_v = self._states(0.0)
        self._mocap = []  # (obstacle index, mocap id)
        self._geom_owner = np.full(model.ngeom, -1, dtype=np.int64)
        for i, ob in enumerate(obstacles):
            body = model.body(f"{OBSTACLE_PREFIX}{ob.id}")
            if ob.dynamic:
                self._mocap.append((i, int(model.body_mocapid[body.id])))
            self._geom_owner[model.body_geomadr[body.id]:model.body_geomadr[body.id] + model.body_geomnum[body.id]] = i
        self._robot_geom = np.zeros(model.ngeom, dtype=bool)
        self._robot_geom[list(self.go2.robot_geom_ids)] = True
        # the body the clearance is measured to: what obstacles collide with, the real-size hulls
        # and the collision primitives (a foot sphere or the chin sphere pokes out of its hull)
        robot = sorted(self.go2.robot_geom_ids)
        self._body_geoms = np.array([g for g in robot if model.geom_contype[g] or model.geom_conaffinity[g]],
                                    dtype=np.int64)
        self._body_rbound = model.geom_rbound[self._body_geoms].copy()
        self._obstacle_geoms = [np.flatnonzero(self._geom_owner == i) for i in range(len(obstacles))]
        # the hulls take part in collision detection only while an obstacle is near (they can meet
        # nothing else): the far case keeps the cost of the physics without them
        self._hulls = np.array([g for g in robot if model.geom(g).name.startswith(HULL_PREFIX)], dtype=np.int64)
        self._hull_affinity = model.geom_conaffinity[self._hulls].copy()
        self._hulls_on = True
        self._hulls_enable(False)
        self.contact_since = np.zeros(len(obstacles), dtype=bool)
        self.energy_since_j = 0.0
        self._frac = (np.arange(1, self.substeps + 1) / self.substeps)[:, None]
        self._mocap_rows = [i for i, _ in self._mocap]
        self._mocap_ids = [mid for _, mid in self._mocap]
        # how far each obstacle's geoms reach from its reference point (a stick trails its tip)
        self._mocap_extent_m = np.array([_extent_m(obstacles[i]) for i in self._mocap_rows])
        fixed = [ob for ob in obstacles if not ob.dynamic]
        self._fixed_xy = np.array([ob.state(0.0)[0][:2] for ob in fixed]).reshape(-1, 2)
        self._fixed_extent_m = np.array([_extent_m(ob) for ob in fixed])
        #: Obstacle-to-base distance (m, beyond its extent) under which substeps are resolved.
        self.near_m = 1.5
        #: Called as ``hook(data, t_s)`` after every physics substep of :meth:`step_tick`, with the
        #: trial time the obstacles stand at (m, W poses in ``data``): a sensor that samples the
        #: scene between control ticks (the LiDAR fires continuously). While one is set, moving
        #: obstacles are placed substep by substep even when far from the robot.
        self.substep_hook = None
        # the Go2's actuators drive its 12 joints one to one: power = Σ|τ · joint velocity| with the
        # motor's torque τ = servo force − k·q̇ (the back-EMF part the joint damping takes back)
        self._force, self._vel = self.data.actuator_force, self.data.actuator_velocity
        self._back_emf = (self.model.actuator_user[:, 0].copy() if self.model.nuser_actuator >= 1
                          else np.zeros(self.model.nu))
        #: Each substep's actuator forces (N·m) and velocities (rad/s), for the tick's energy.
        self._forces = np.zeros((self.substeps, self.model.nu))
        self._vels = np.zeros((self.substeps, self.model.nu))
        #: The hook's time offset (s) after each substep within the tick.
        self._hook_dt = [self.dt_s * float(f) for f in self._frac[:, 0]]
        #: The joint commands' delay line (:class:`aprebot_sim.world.dynamics.JointDelay`): called
        #: as ``joint_delay.apply(data, substep)`` before every physics substep of
        #: :meth:`step_tick` and :meth:`settle`; None: the commands in ``data.ctrl`` act at once.
        self.joint_delay = None

    def reset(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """A fresh episode: the Go2 standing at (x, y) m heading ``yaw_rad`` (W), the obstacles at
        their t = 0 poses, the trial clock at 0."""
        mujoco.mj_resetData(self.model, self.data)
        self.go2.reset(self.data, x_m, y_m, yaw_rad)
        self.t_s = 0.0
        self.obstacle_p, self.obstacle_v = self._states(0.0)
        if self._mocap:
            self.data.mocap_pos[self._mocap_ids] = self.obstacle_p[self._mocap_rows]
            self.data.mocap_quat[self._mocap_ids] = [self.obstacles[i].quat(0.0) for i in self._mocap_rows]
        mujoco.mj_forward(self.model, self.data)

    def _states(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference points (M, 3) m and velocities (M, 3) m/s of all obstacles at ``t_s``."""
        states = [ob.state(t_s) for ob in self.obstacles]
        m = len(states)
        return (np.array([s[0] for s in states], dtype=float).reshape(m, 3),
                np.array([s[1] for s in states], dtype=float).reshape(m, 3))

    def settle(self, seconds: float, before_tick) -> None:
        """Let the robot stand (``before_tick()`` sets the controls; with a :attr:`joint_delay`
        it also pushes them) with the obstacles frozen at t = 0."""
        delay = self.joint_delay
        for _ in range(int(round(seconds / self.dt_s))):
            before_tick()
            if delay is None:
                mujoco.mj_step(self.model, self.data, nstep=self.substeps)
                continue
            for s in range(self.substeps):
                delay.apply(self.data, s)
                mujoco.mj_step(self.model, self.data)
        self.contact_since[:] = False
        self.energy_since_j = 0.0

    def step_tick(self) -> None:
        """Advance one control tick: obstacles move every substep; contacts and energy accumulate.

        Obstacles farther than :attr:`near_m` from the base cannot touch the robot within a tick:
        moving ones jump to their end-of-tick pose at once, and contacts are inspected (and the
        body hulls collide) only while some obstacle (moving or static) is near, which keeps the
        common far case at the cost of the walking physics alone.
        """
        m, d = self.model, self.data
        t1 = self.t_s + self.dt_s
        base = d.xpos[self.go2.base_body_id]
        near = False  # a moving obstacle is near: move it substep by substep
        hook = self.substep_hook
        new_p, new_v = self._states(t1)
        if self._mocap:
            ids, rows = self._mocap_ids, self._mocap_rows
            p0, p1 = self.obstacle_p[rows], new_p[rows]
            d.mocap_quat[ids] = [self.obstacles[i].quat(t1) for i in rows]
            reach = np.sqrt(((p1[:, :2] - base[:2]) ** 2).sum(axis=1)) - self._mocap_extent_m
            near = bool((reach < self.near_m).any())
            if not near and hook is None:
                d.mocap_pos[ids] = p1
        interpolate = bool(self._mocap) and (near or hook is not None)
        inspect = near
        if not inspect and len(self._fixed_xy):
            reach = np.sqrt(((self._fixed_xy - base[:2]) ** 2).sum(axis=1)) - self._fixed_extent_m
            inspect = bool((reach < self.near_m).any())
        self._hulls_enable(inspect)
        force, vel, forces, vels = self._force, self._vel, self._forces, self._vels
        t0, dt = self.t_s, self.dt_s
        delay = self.joint_delay
        for s in range(self.substeps):
            if interpolate:
                d.mocap_pos[ids] = p0 + (p1 - p0) * self._frac[s]
            if delay is not None:
                delay.apply(d, s)
            mujoco.mj_step(m, d)
            forces[s] = force
            vels[s] = vel
            if inspect and d.ncon:
                self._contacts()
            if hook is not None:
                hook(d, t0 + self._hook_dt[s])
        # Σ over the substeps, in order, of Σ_joints |τ·q̇| (each row's sum is the sum of that
        # substep's 12 terms alone: the same float as summed substep by substep)
        energy = 0.0
        for e in np.abs((forces - self._back_emf * vels) * vels).sum(axis=1).tolist():
            energy += e
        self.energy_since_j += energy * float(m.opt.timestep)
        self.t_s = t1
        self.obstacle_p, self.obstacle_v = new_p, new_v

    def _hulls_enable(self, on: bool) -> None:
        if on != self._hulls_on and len(self._hulls):
            self.model.geom_conaffinity[self._hulls] = self._hull_affinity if on else 0
        self._hulls_on = on

    def _contacts(self) -> None:
        g = self.data.contact.geom[: self.data.ncon]
        a, b = g[:, 0], g[:, 1]
        owner_a, owner_b = self._geom_owner[a], self._geom_owner[b]
        hit = (self._robot_geom[a] & (owner_b >= 0)) | (self._robot_geom[b] & (owner_a >= 0))
        if hit.any():
            owners = np.where(owner_a[hit] >= 0, owner_a[hit], owner_b[hit])
            self.contact_since[owners] = True

    def body_clearance_m(self, range_m: float = CLEARANCE_RANGE_M) -> np.ndarray:
        """(M,) m: per obstacle, the smallest distance from its geoms to the robot's real-size body
        (the body hulls and the collision primitives: every robot geom an obstacle can touch) now,
        0 when they touch or overlap, ``range_m`` when farther than that.

        Exact (``mj_geomDistance``) for the pairs whose lower bound (the obstacle geom's distance
        to the body geom's centre less that geom's bounding radius) comes within the best
        distance found so far, nearest first; the others cannot be nearer, and an obstacle whose
        surface is farther from the base than the body reaches plus ``range_m`` is skipped.
        Positions are those of the last physics substep's collision pass (the contacts' own state).
        """
        m, d = self.model, self.data
        out = np.full(len(self.obstacles), float(range_m))
        body_c = d.geom_xpos[self._body_geoms]
        base = d.xpos[self.go2.base_body_id]
        reach = float(np.max(np.sqrt(((body_c - base) ** 2).sum(axis=1)) + self._body_rbound))
        for i, geoms in enumerate(self._obstacle_geoms):
            if self.obstacles[i].surface_distance_m(self.t_s, base) - reach >= range_m:
                continue  # the whole body lies within `reach` of the base: out of range
            best = float(range_m)
            for g in geoms:
                lower = _point_geom_distance(m, d, int(g), body_c) - self._body_rbound
                for j in np.argsort(lower):
                    if lower[j] >= best:
                        break
                    best = min(best, mujoco.mj_geomDistance(m, d, int(g), int(self._body_geoms[j]), best, None))
            out[i] = max(best, 0.0)
        return out

    def take_contacts_and_energy(self) -> tuple[np.ndarray, float]:
        """Contacts (M,) and energy (J) accumulated since the last call; resets both."""
        c, e = self.contact_since.copy(), self.energy_since_j
        self.contact_since[:] = False
        self.energy_since_j = 0.0
        return c, e
