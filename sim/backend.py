"""The simulated Go2 behind the :class:`aprebot.robot.interface.Robot` interface, plus its ground truth.

``SimRobot(trial, config)`` builds the trial's world, stands the robot up, and then, each
:meth:`wait_tick`, runs the walking policy on the last command and steps physics one 20 ms
control tick, with the MID-360, the RGB-D camera and odometry sampling on the way. The
controller only sees what a real Go2 would give it (frames, noisy odometry).

It runs skills (``supports_skills``): a command's skill is played on the servos by a
:class:`aprebot_sim.skill_player.SkillPlayer` in place of the walking policy until it completes;
then the walking policy starts again from zero memory on the latest velocity command.

Ground truth — :meth:`truth` for the metrics, :meth:`oracle_tracks` for the clearly named
privileged perception mode — is here and nowhere in ``aprebot``'s perception.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aprebot.core.messages import TrackSet
from aprebot.robot.interface import NO_SKILL, CommandWatchdog, Robot, RobotError, RobotHealth, SkillState, TruthSample
from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig, VelocityCommand, rig_from_config
from aprebot.core.transforms import Transform
from aprebot_sim.faults import FaultInjector
from aprebot_sim.go2 import Go2Params
from aprebot_sim.locomotion import Locomotion, LocomotionParams, WalkingPolicy
from aprebot_sim.odometry import OdometryModel
from aprebot_sim.skill_player import SkillPlayer
from aprebot_sim.world import LIDAR_SITE, RGBD_CAMERA, World, build_world

__all__ = ["SimRobot", "Oracle", "VideoRecorder", "locomotion_params"]

#: Seconds the robot stands under the policy (obstacles frozen) before the trial clock starts.
SETTLE_S = 1.5  # the walking policy turns ~0.1 rad at zero command until its yaw trim settles (~1 s)
_POLICY_CACHE: dict = {}  # the loaded ONNX policy, shared by every robot of the process


def locomotion_params(config) -> LocomotionParams:
    """The walking stack's limits from the config's ``locomotion`` section."""
    lc = config.locomotion
    mx, my, mw = lc.max_command
    return LocomotionParams(command_min=(lc.min_vx_m_s, -my, -mw), command_max=(mx, my, mw),
                            slew_per_tick=tuple(lc.slew_per_tick))


def _policy() -> WalkingPolicy:
    """A walking policy of its own (last action, buffers) on the process's one ONNX session:
    trials in an eval worker load the model once, and robots alive at once stay independent."""
    if "policy" not in _POLICY_CACHE:
        _POLICY_CACHE["policy"] = WalkingPolicy()
    return _POLICY_CACHE["policy"].clone()


class SimRobot(Robot):
    """One trial's simulated Go2. Sensors are built by :meth:`enable_sensors` (privileged runs
    need neither LiDAR nor rendering); ``chase_camera`` enables :meth:`chase_frame` for videos.

    Skills: :meth:`send` starts the skill a command carries unless one runs (refused: the running
    one is never cut); while it runs it owns the legs (the walking policy does not run, and the
    watchdog only zeroes the walking command); the tick it ends, the walking policy is reset and
    walks on the latest velocity command. ``skills_started`` and ``skills_refused`` count them.

    ``faults`` (:class:`aprebot_sim.faults.FaultSpec`) are injected between the sensors and what
    :meth:`lidar`, :meth:`rgbd` and :meth:`odometry` return, seeded from the trial seed;
    :meth:`fault_stats` counts what they did."""

    supports_skills = True

    def __init__(self, trial, config, *, chase_camera: bool = False, seed: int | None = None, faults=None):
        self.trial = trial
        self.config = config
        self.seed = trial.seed if seed is None else int(seed)
        self._faults = FaultInjector(faults, trial, seed=self.seed)  # between the sensors and the controller
        self._rig = rig_from_config(config)
        model, obstacles = build_world(trial, self._rig, go2_params=Go2Params())
        self.model = model
        loco_params = locomotion_params(config)
        self.world = World(model, obstacles, loco_params.substeps)
        self.go2 = self.world.go2
        self.loco = Locomotion(model, self.go2, loco_params, _policy())
        self.control_period_s = self.world.dt_s
        rs = trial.robot_start
        self.world.reset(rs[0], rs[1], rs[2])
        self.loco.reset()
        self.world.settle(SETTLE_S, lambda: self.loco.update(self.world.data))
        sc = config.sim
        self._fall_limits = (sc.fall_height_m, sc.fall_tilt_rad)  # (m, rad), read once: used every tick
        self.watchdog = CommandWatchdog(config.robot.command_timeout_s, name="sim")
        self.skills = SkillPlayer(self.model, self.go2)
        self.skills_started = 0
        self.skills_refused = 0
        self._velocity = (0.0, 0.0, 0.0)  # the latest velocity command (body m/s, rad/s)
        self._odom_model = OdometryModel(
            pos_noise_m=sc.odom_pos_noise_m, vel_noise_m_s=sc.odom_vel_noise_m_s,
            yaw_noise_rad=sc.odom_yaw_noise_rad, drift_m_per_m=sc.odom_drift_m_per_m,
            seed=self.seed * 7919 + 1)
        self._faults.scale_noise(self._odom_model)
        self._lidar = None
        self._camera = None
        self._chase = None
        self._pending_lidar: LidarFrame | None = None
        self._pending_rgbd: RGBDFrame | None = None
        self._odom = self._measure_odometry()
        # facts for the metrics (TruthSource)
        self.obstacles = obstacles
        self.obstacle_ids = np.array([o.id for o in obstacles], dtype=np.int64)
        self.obstacle_radius_m = np.array([o.radius_m for o in obstacles], dtype=float)
        self.obstacle_dynamic = np.array([o.dynamic for o in obstacles], dtype=bool)
        self.obstacle_kinds = tuple(o.kind for o in obstacles)
        ids = list(self.obstacle_ids)
        self.primary_index = ids.index(trial.primary_id) if trial.primary_id in ids else 0
        self._dynamic_rows = np.flatnonzero(self.obstacle_dynamic)
        self._oracle = Oracle(self._oracle_now, [o for o in obstacles if not o.dynamic])
        self._fallen = RobotHealth()
        if chase_camera:
            from aprebot_sim.camera import ChaseCamera

            self._chase = ChaseCamera(model, model.body(self.go2.base_body_id).name)

    # -- sensors ---------------------------------------------------------------------------

    def enable_sensors(self, *, lidar: bool, camera: bool) -> None:
        """Build the sensors a perception mode reads (rendering only when a camera is needed)."""
        lc, cc, sc = self.config.lidar, self.config.camera, self.config.sim
        if lidar and self._lidar is None:
            from aprebot_sim.lidar import Mid360

            self._lidar = Mid360(self.model, LIDAR_SITE, rate_hz=lc.rate_hz, points_per_frame=lc.points_per_frame,
                                 range_min_m=lc.range_min_m, range_max_m=lc.range_max_m,
                                 range_noise_m=sc.lidar_range_noise_m, dropout=sc.lidar_dropout,
                                 exclude_geom_ids=self.go2.robot_geom_ids, seed=self.seed * 7919 + 2)
            self._faults.scale_noise(self._lidar)
        if camera and self._camera is None:
            from aprebot_sim.camera import RGBDCamera

            k = self._rig.intrinsics
            self._camera = RGBDCamera(self.model, RGBD_CAMERA, width=k.width, height=k.height, rate_hz=cc.rate_hz,
                                      depth_min_m=cc.depth_min_m, depth_max_m=cc.depth_max_m,
                                      depth_noise_coeff=sc.depth_noise_coeff_1_m,
                                      hole_fraction=sc.depth_hole_fraction, seed=self.seed * 7919 + 3)
            self._faults.scale_noise(self._camera)

    def _measure_odometry(self) -> Odometry:
        d, g = self.world.data, self.go2
        return self._odom_model.measure(self.world.t_s, g.base_position(d), g.base_quat(d),
                                        g.base_velocity_world(d), g.base_angvel_body(d))

    # -- Robot interface ----------------------------------------------------------------------

    @property
    def rig(self) -> SensorRig:
        return self._rig

    def now_s(self) -> float:
        return self.world.t_s

    def odometry(self) -> Odometry:
        return self._odom

    def lidar(self) -> LidarFrame | None:
        f, self._pending_lidar = self._pending_lidar, None
        return f

    def rgbd(self) -> RGBDFrame | None:
        f, self._pending_rgbd = self._pending_rgbd, None
        return f

    def send(self, command: VelocityCommand) -> None:
        t = self.world.t_s
        self.watchdog.feed(t)
        self._velocity = (command.vx, command.vy, command.yaw_rate)
        self.loco.set_command(*self._velocity)
        if command.skill is not None:
            if self.skills.start(command.skill, t):
                self.skills_started += 1
            else:  # one is running: it owns the legs until it completes
                self.skills_refused += 1

    def skill_state(self) -> SkillState:
        plan = self.skills.plan
        if plan is None:
            return NO_SKILL
        return SkillState(True, plan.command.name, self.skills.remaining_s(self.world.t_s))

    def wait_tick(self) -> None:
        w = self.world
        stopped = self.watchdog.expired(w.t_s)
        if stopped:  # no command for robot.command_timeout_s: stop walking (a skill ends by itself)
            self.loco.set_command(0.0, 0.0, 0.0)
        # a running skill's joint targets, else the walking policy's (restarted when a skill ends)
        self.skills.drive(w.data, w.t_s, self.loco, (0.0, 0.0, 0.0) if stopped else self._velocity)
        w.step_tick()
        t = w.t_s
        if self._lidar is not None:  # each sensor's output through the faults (dropped, delayed)
            frame = self._faults.lidar(self._lidar.update(w.data, t), t)
            if frame is not None:
                self._pending_lidar = frame
        if self._camera is not None:
            frame = self._faults.rgbd(self._camera.update(w.data, t), t)
            if frame is not None:
                self._pending_rgbd = frame
        odom = self._faults.odometry(self._measure_odometry(), t)
        if odom is not None:  # None: a delayed sample is not due yet, the last one stands
            self._odom = odom
        fallen, reason = self.go2.fallen(w.data, *self._fall_limits)
        self._fallen = RobotHealth(bool(fallen), reason)

    def health(self) -> RobotHealth:
        return self._fallen

    def fault_stats(self) -> dict:
        """What the injected sensor faults did so far (:meth:`aprebot_sim.faults.FaultInjector.stats`:
        frames dropped per sensor, blackout frames, ...); zero counters without faults."""
        return self._faults.stats()

    def close(self) -> None:
        for s in (self._camera, self._chase):
            if s is not None:
                s.close()
        self._camera = self._chase = None

    # -- ground truth (metrics, oracle) -----------------------------------------------------

    def true_base_position(self) -> np.ndarray:
        """The true base position (3,) m in W now; unlike :meth:`truth` it takes nothing away
        (``truth`` hands over the contacts and energy accumulated for the trial's metrics)."""
        return self.go2.base_position(self.world.data)

    @property
    def oracle_tracks(self) -> "Oracle":
        """ORACLE (privileged perception only): ``robot.oracle_tracks()`` gives the true states of
        the moving obstacles now and, for each, the point of its body nearest the true camera (W,
        m); ``robot.oracle_tracks.static_xy(...)`` the static clutter's cells (:class:`Oracle`).
        ``oracle=robot.oracle_tracks`` is what the privileged mode is built with."""
        return self._oracle

    def _oracle_now(self) -> tuple[TrackSet, np.ndarray]:
        t = self.world.t_s
        rows = self._dynamic_rows
        if not len(rows):
            return TrackSet.empty(), np.zeros((0, 3))
        d, g = self.world.data, self.go2
        cam = Transform.from_pose(g.base_position(d), g.base_quat(d)).apply(self._rig.body_from_camera.t)
        near_cam = np.array([self.obstacles[i].closest_point(t, cam) for i in rows])
        tracks = TrackSet.from_arrays(self.obstacle_ids[rows], self.world.obstacle_p[rows],
                                      self.world.obstacle_v[rows], self.obstacle_radius_m[rows],
                                      [self.obstacle_kinds[i] for i in rows])
        return tracks, near_cam

    def truth(self) -> TruthSample:
        """Ground truth now, with contacts and joint energy accumulated since the last call, the
        base orientation and each obstacle's clearance to the real-size body (body hulls)."""
        d, g, t = self.world.data, self.go2, self.world.t_s
        p_r = self.true_base_position()
        contact, energy = self.world.take_contacts_and_energy()
        m = len(self.obstacles)
        return TruthSample(
            t_s=t, robot_p=p_r, robot_v=g.base_velocity_world(d), robot_yaw=g.base_yaw(d),
            obstacle_closest=np.array([o.closest_point(t, p_r) for o in self.obstacles]).reshape(m, 3),
            obstacle_p=self.world.obstacle_p, obstacle_v=self.world.obstacle_v,
            contact=contact, fallen=self._fallen.fallen, energy_increment_j=energy,
            robot_quat=g.base_quat(d), body_clearance_m=self.world.body_clearance_m())

    def chase_frame(self) -> np.ndarray:
        """The chase camera's view now, (H, W, 3) uint8 RGB (needs ``chase_camera=True``)."""
        return self._chase.render(self.world.data)


class Oracle:
    """The privileged mode's view of the simulator's ground truth (never handed to a real mode).

    Calling it returns ``(tracks, near_camera)``: the moving obstacles' true states (TrackSet, W)
    and per track the point of its body nearest the true camera (n, 3) m. :meth:`static_xy` gives
    the static clutter (walls, boxes) as occupied cells of a world grid, what the LiDAR's static
    map reports as ``Perception.static_xy``.
    """

    def __init__(self, now, clutter: list):
        self._now = now
        self._clutter = clutter
        self._cells: dict[float, np.ndarray] = {}

    def __call__(self) -> tuple[TrackSet, np.ndarray]:
        return self._now()

    def static_xy(self, center_xy_m, radius_m: float, cell_m: float) -> np.ndarray:
        """(n, 2) m, W: centres of the ``cell_m`` grid cells (cell (i, j) centred at (i + ½, j + ½)
        · cell, as the LiDAR's static map) covered by a static box's footprint, with the centre
        within ``radius_m`` (horizontal) of ``center_xy_m``; sorted by x, then y. Every box
        stands on the floor, so every one reaches the low heights the decision layer keeps clear."""
        if radius_m <= 0 or not self._clutter:
            return np.zeros((0, 2))
        key = float(cell_m)
        if key not in self._cells:  # the clutter never moves: its cells once per grid
            cells = np.concatenate([b.cells_xy(key) for b in self._clutter])
            self._cells[key] = np.unique(cells, axis=0)
        cells = self._cells[key]
        c = np.asarray(center_xy_m, dtype=float)
        near = np.hypot(cells[:, 0] - c[0], cells[:, 1] - c[1]) <= radius_m
        return cells[near]


class VideoRecorder:
    """An MP4 of the chase camera at ``fps``, written frame by frame (opencv's mp4v encoder)."""

    def __init__(self, robot: SimRobot, path: str | Path, fps: float):
        import cv2  # deferred: only videos need opencv

        self._robot = robot
        self._every = max(1, int(round(1.0 / (fps * robot.control_period_s))))
        self._path = Path(path)
        self._writer = None
        self._cv2 = cv2
        self._fps = 1.0 / (self._every * robot.control_period_s)
        self.frames = 0

    def on_tick(self, k: int, t_s: float) -> None:
        """The mission's per-tick hook: add a frame on every ``1/(fps·period)``-th tick ``k``."""
        if k % self._every:
            return
        rgb = self._robot.chase_frame()
        if self._writer is None:
            h, w = rgb.shape[:2]
            fourcc = self._cv2.VideoWriter_fourcc(*"mp4v")
            self._writer = self._cv2.VideoWriter(str(self._path), fourcc, self._fps, (w, h))
            if not self._writer.isOpened():
                self._writer = None
                raise RobotError(f"{self._path}: opencv cannot open an MP4 writer (mp4v)")
        self._writer.write(self._cv2.cvtColor(rgb, self._cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        """Finish the MP4 (idempotent)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
