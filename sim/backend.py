"""The simulated Go2 behind the :class:`aprebot.robot.interface.Robot` interface, plus its ground truth.

``SimRobot(trial, config)`` builds the trial's world, stands the robot up, and then, each
:meth:`wait_tick`, runs the walking policy on the last command and steps physics one 20 ms
control tick, with the MID-360, the RGB-D camera and odometry sampling on the way. The
controller only sees what a real Go2 would give it (frames, noisy odometry).

It runs skills (``supports_skills``): a command's skill is played on the servos by a
:class:`aprebot_sim.world.skill_player.SkillPlayer` in place of the walking policy until it completes;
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
from aprebot.robot.envelope import SpeedEnvelope
from aprebot_sim.sensors.faults import Delay, FaultInjector
from aprebot_sim.world.dynamics import CommandDelay, DynamicsSpec, JointDelay, perturb_model
from aprebot_sim.world.go2 import Go2Settings, servo_bias
from aprebot_sim.world.locomotion import Locomotion, LocomotionSettings, WalkingPolicy
from aprebot_sim.sensors.odometry import OdometryModel
from aprebot_sim.world.skill_player import SkillPlayer
from aprebot_sim.world.scene import LIDAR_SITE, RGBD_CAMERA, World, build_world

__all__ = ["SimRobot", "Oracle", "VideoRecorder", "locomotion_settings"]

#: Seconds the robot stands under the policy (obstacles frozen) before the trial clock starts.
SETTLE_S = 1.5  # the walking policy turns ~0.1 rad at zero command until its yaw trim settles (~1 s)
_POLICY_CACHE: dict = {}  # the loaded ONNX policy, shared by every robot of the process


def locomotion_settings(config) -> LocomotionSettings:
    """The walking stack's limits: the config's speed envelope (section ``envelope``, the same
    :class:`aprebot.robot.envelope.SpeedEnvelope` the real Go2's bridge applies) at the control
    period."""
    env = SpeedEnvelope(config.envelope, LocomotionSettings.control_dt_s)
    return LocomotionSettings(command_min=env.command_min, command_max=env.command_max,
                            slew_per_tick=env.slew_per_tick)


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
    walks on the latest velocity command. ``skills_started`` and ``skills_refused`` count them,
    ``skill_log`` holds each start.

    ``faults`` (:class:`aprebot_sim.sensors.faults.FaultSpec`) are injected between the sensors and what
    :meth:`lidar`, :meth:`rgbd` and :meth:`odometry` return, seeded from the trial seed;
    :meth:`fault_stats` counts what they did.

    ``dynamics`` (:class:`aprebot_sim.world.dynamics.DynamicsSpec`, its text or None) perturbs
    the robot's dynamics and sensor timing over the config's ``sim_dynamics``
    (:meth:`DynamicsSpec.effective`; :attr:`dynamics` is what the trial runs with): friction,
    payload and motor strength in this trial's own model, the controller's commands (:meth:`send`)
    through a :class:`aprebot_sim.world.dynamics.CommandDelay` (``action_delay_s``: each applied,
    the watchdog fed and a skill started, at the first tick at or after send + D), the joint
    commands through a :class:`aprebot_sim.world.dynamics.JointDelay` (``joint_delay_s``), the
    camera's frames and the odometry through latency queues upstream of the faults;
    :meth:`dynamics_record` says what was applied."""

    supports_skills = True

    def __init__(self, trial, config, *, chase_camera: bool = False, seed: int | None = None, faults=None,
                 dynamics=None):
        self.trial = trial
        self.config = config
        self.seed = trial.seed if seed is None else int(seed)
        self._faults = FaultInjector(faults, trial, seed=self.seed)  # between the sensors and the controller
        #: The dynamics perturbation the trial runs with (the config's, with ``dynamics`` over it).
        self.dynamics = dyn = DynamicsSpec.effective(config, dynamics)
        self._rig = rig_from_config(config)
        model, obstacles = build_world(trial, self._rig, go2_params=Go2Settings())
        self._dynamics_model = perturb_model(model, dyn)  # the trial's own copy; nothing when nominal
        self.model = model
        loco_params = locomotion_settings(config)
        self.world = World(model, obstacles, loco_params.substeps)
        self.go2 = self.world.go2
        self.loco = Locomotion(model, self.go2, loco_params, _policy())
        self.control_period_s = self.world.dt_s
        self._joint_delay = None
        if dyn.joint_delay_s > 0.0:
            self._joint_delay = JointDelay(model, self.go2, dyn.joint_delay_s, loco_params.substeps)
            self.world.joint_delay = self._joint_delay
        #: The controller's commands on their way to the robot (None: they act at once).
        self.command_delay = (CommandDelay(dyn.action_delay_s, self.control_period_s)
                              if dyn.action_delay_s > 0.0 else None)
        rs = trial.robot_start
        self.world.reset(rs[0], rs[1], rs[2])
        self.loco.reset()
        if self._joint_delay is None:
            self.world.settle(SETTLE_S, lambda: self.loco.update(self.world.data))
        else:  # the delayed robot stands up under its own delay
            self._joint_delay.prime(self.world.data)
            self.world.settle(SETTLE_S, self._settle_tick)
        sc = config.sim
        self._fall_limits = (sc.fall_height_m, sc.fall_tilt_rad)  # (m, rad), read once: used every tick
        self.watchdog = CommandWatchdog(config.robot.command_timeout_s, name="sim")
        self.skills = SkillPlayer(self.model, self.go2, strength=dyn.motor_strength)
        self.skills_started = 0
        self.skills_refused = 0
        #: Each skill the robot started: (t s when it started, the SkillCommand), in order.
        self.skill_log: list[tuple[float, object]] = []
        self._velocity = (0.0, 0.0, 0.0)  # the latest velocity command (body m/s, rad/s)
        self._joint_command = None  # external (q rad, kp, kd) per joint: set_joint_command
        self._odom_model = OdometryModel(
            pos_noise_m=sc.odom_pos_noise_m, vel_noise_m_s=sc.odom_vel_noise_m_s,
            yaw_noise_rad=sc.odom_yaw_noise_rad, drift_m_per_m=sc.odom_drift_m_per_m,
            seed=self.seed * 7919 + 1)
        self._faults.scale_noise(self._odom_model)
        self._lidar = None
        self._camera = None
        self._chase = None
        self._lidar_new: list[LidarFrame] = []  # frames completed during this tick (substep hook)
        self._pending_lidar: list[LidarFrame] = []  # frames delivered, not yet read by lidar()
        self._pending_rgbd: RGBDFrame | None = None
        self._camera_latency = Delay(dyn.camera_latency_s)  # the robot's own, upstream of the faults
        self._odom_latency = Delay(dyn.odom_latency_s)
        # the odometry sample a tick delivers is measured at the substep odom_latency_s before
        # a later tick (None: at the tick's end); _substep_k counts the tick's substeps
        self._odom_substep, self._odom_sample, self._substep_k = None, None, 0
        if dyn.odom_latency_s > 0.0:
            n, steps = loco_params.substeps, int(round(dyn.odom_latency_s / float(model.opt.timestep)))
            if (-steps) % n:
                self._odom_substep = (-steps) % n - 1
                self.world.substep_hook = self._substep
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
            from aprebot_sim.sensors.camera import ChaseCamera

            self._chase = ChaseCamera(model, model.body(self.go2.base_body_id).name)

    # -- sensors ---------------------------------------------------------------------------

    def enable_sensors(self, *, lidar: bool, camera: bool) -> None:
        """Build the sensors a perception mode reads (rendering only when a camera is needed)."""
        lc, cc, sc = self.config.lidar, self.config.camera, self.config.sim
        if lidar and self._lidar is None:
            from aprebot_sim.sensors.lidar import Mid360

            self._lidar = Mid360(self.model, LIDAR_SITE, rate_hz=lc.rate_hz, points_per_frame=lc.points_per_frame,
                                 range_min_m=lc.range_min_m, range_max_m=lc.range_max_m,
                                 range_noise_m=sc.lidar_range_noise_m, dropout=sc.lidar_dropout,
                                 exclude_geom_ids=self.go2.robot_geom_ids, seed=self.seed * 7919 + 2)
            self._faults.scale_noise(self._lidar)
            self._lidar.update(self.world.data, self.world.t_s)  # starts the scan clock now
            self.world.substep_hook = self._lidar_substep if self._odom_substep is None else self._substep
        if camera and self._camera is None:
            from aprebot_sim.sensors.camera import RGBDCamera

            k = self._rig.intrinsics
            self._camera = RGBDCamera(self.model, RGBD_CAMERA, width=k.width, height=k.height, rate_hz=cc.rate_hz,
                                      depth_min_m=cc.depth_min_m, depth_max_m=cc.depth_max_m,
                                      depth_noise_coeff=sc.depth_noise_coeff_1_m,
                                      hole_fraction=sc.depth_hole_fraction, seed=self.seed * 7919 + 3)
            self._faults.scale_noise(self._camera)

    def _measure_odometry(self, t_s: float | None = None) -> Odometry:
        d, g = self.world.data, self.go2
        return self._odom_model.measure(self.world.t_s if t_s is None else t_s, g.base_position(d), g.base_quat(d),
                                        g.base_velocity_world(d), g.base_angvel_body(d))

    def _settle_tick(self) -> None:
        """A settling tick under the joint delay: the walking policy's targets into the line."""
        self.loco.update(self.world.data)
        self._joint_delay.push(self.world.data)

    def _substep(self, data, t_s: float) -> None:
        """The substep hook with an odometry latency: the LiDAR's rays (when on) and, at its
        substep, the odometry sample a later tick delivers."""
        if self._lidar is not None:
            self._lidar_substep(data, t_s)
        if self._substep_k == self._odom_substep:
            self._odom_sample = self._measure_odometry(t_s)
        self._substep_k += 1

    # -- Robot interface ----------------------------------------------------------------------

    @property
    def rig(self) -> SensorRig:
        return self._rig

    @property
    def camera(self) -> "RGBDCamera | None":
        """The simulated RGB-D camera (None until :meth:`enable_sensors` turns it on)."""
        return self._camera

    def now_s(self) -> float:
        return self.world.t_s

    def odometry(self) -> Odometry:
        return self._odom

    def _lidar_substep(self, data, t_s: float) -> None:
        """The MID-360 fires continuously: the rays due by each physics substep (2.5 ms) are cast
        from the scene as it stands then, each stamped with its own time."""
        frame = self._lidar.update(data, t_s)
        if frame is not None:
            self._lidar_new.append(frame)

    def lidar(self) -> LidarFrame | None:
        """Every point of the frames completed since the last call, as one frame (each point keeps
        its own stamp: :meth:`LidarFrame.merge`); None when none completed."""
        frames, self._pending_lidar = self._pending_lidar, []
        return LidarFrame.merge(frames)

    def rgbd(self) -> RGBDFrame | None:
        f, self._pending_rgbd = self._pending_rgbd, None
        return f

    def send(self, command: VelocityCommand) -> None:
        """Hand ``command`` to the robot: at once, or with ``action_delay_s`` into the command line
        (:meth:`wait_tick` applies it when it arrives)."""
        if self.command_delay is not None:
            self.command_delay.push(self.world.t_s, command)
            return
        self._arrive(command)

    def _arrive(self, command: VelocityCommand) -> None:
        """``command`` reaches the robot now: the watchdog is fed, the walking command set, and
        its skill started unless one runs (refused: counted)."""
        t = self.world.t_s
        self.watchdog.feed(t)
        self._velocity = (command.vx, command.vy, command.yaw_rate)
        self.loco.set_command(*self._velocity)
        if command.skill is not None:
            if self.skills.start(command.skill, t):
                self.skills_started += 1
                self.skill_log.append((t, command.skill))
            else:  # one is running: it owns the legs until it completes
                self.skills_refused += 1

    def set_joint_command(self, q_rad, kp_nm_rad, kd_nms_rad) -> None:
        """Drive the servos from outside from the next tick on: joint targets (12,) rad and gains
        (12,) N·m/rad, N·m·s/rad, policy (Unitree motor) order — a low-level controller of its own,
        such as the Go2 bridge through the stand-in's ``rt/lowcmd``. The walking policy and the
        skills then stand aside (velocity commands and the watchdog no longer move the legs).
        Not delayed by ``action_delay_s`` (the controller's command path); ``joint_delay_s``
        delays it at the servos."""
        self._joint_command = tuple(np.array(x, dtype=float).reshape(12) for x in (q_rad, kp_nm_rad, kd_nms_rad))

    def skill_state(self) -> SkillState:
        plan = self.skills.plan
        if plan is None:
            return NO_SKILL
        return SkillState(True, plan.command.name, self.skills.remaining_s(self.world.t_s))

    def wait_tick(self) -> None:
        w = self.world
        if self.command_delay is not None:  # the commands that reach the robot by this tick, in order
            for command in self.command_delay.due(w.t_s):
                self._arrive(command)
        stopped = self.watchdog.expired(w.t_s)
        if stopped:  # no command for robot.command_timeout_s: stop walking (a skill ends by itself)
            self.loco.set_command(0.0, 0.0, 0.0)
        if self._joint_command is not None:  # an outside low-level controller owns the servos
            q, kp, kd = self._joint_command
            s = self.dynamics.motor_strength
            if s != 1.0:  # the motors' strength scales any controller's gains
                kp, kd = kp * s, kd * s
            self.go2.set_servo_gains(kp, kd)
            self.go2.set_joint_targets(w.data, q)
            command = (kp, servo_bias(kp, kd, self.go2.back_emf_nms_rad))
        else:  # a running skill's joint targets, else the walking policy's (restarted when a skill ends)
            self.skills.drive(w.data, w.t_s, self.loco, (0.0, 0.0, 0.0) if stopped else self._velocity)
            command = self.skills.servo_command() if self._joint_delay is not None else None
        if self._joint_delay is not None:  # into the delay line: the servos get it joint_delay_s late
            self._joint_delay.push(w.data, *command)
        self._substep_k = 0
        w.step_tick()
        t = w.t_s
        if self._lidar is not None:  # each sensor's output through the faults (dropped, delayed)
            new, self._lidar_new = self._lidar_new, []
            self._pending_lidar.extend(self._faults.lidar_frames(new, t))
        if self._camera is not None:
            frame = self._camera_latency(self._faults.rgbd(self._camera.update(w.data, t), t), t)
            if frame is not None:
                self._pending_rgbd = frame
        if self.dynamics.odom_latency_s > 0.0:  # the robot's own latency, then the faults
            sample = self._measure_odometry() if self._odom_substep is None else self._odom_sample
            sample = self._odom_latency(sample, t, stamp_s=None if sample is None else sample.t_s)
            odom = self._faults.odometry(sample, t)
        else:
            odom = self._faults.odometry(self._measure_odometry(), t)
        if odom is not None:  # None: a delayed sample is not due yet, the last one stands
            self._odom = odom
        fallen, reason = self.go2.fallen(w.data, *self._fall_limits)
        self._fallen = RobotHealth(bool(fallen), reason)

    def health(self) -> RobotHealth:
        return self._fallen

    def fault_stats(self) -> dict:
        """What the injected sensor faults did so far (:meth:`aprebot_sim.sensors.faults.FaultInjector.stats`:
        frames dropped per sensor, blackout frames, ...); zero counters without faults."""
        return self._faults.stats()

    def dynamics_record(self) -> dict:
        """What a trial's outputs record of its dynamics perturbation ({} when nominal):
        ``dynamics`` its canonical spec text, ``dynamics_values`` every key's effective value,
        and ``dynamics_model`` what was derived (``payload_com_m`` body frame and
        ``base_mass_kg`` with a payload; ``action_delay_s`` as realised in whole control ticks,
        ``joint_delay_s`` in whole physics steps)."""
        dyn = self.dynamics
        if not dyn:
            return {}
        derived = dict(self._dynamics_model)
        if self.command_delay is not None:
            derived["action_delay_s"] = round(self.command_delay.delay_s, 6)
        if self._joint_delay is not None:
            derived["joint_delay_s"] = round(self._joint_delay.delay_s, 6)
        return {"dynamics": dyn.to_text(), "dynamics_values": dyn.values(),
                **({"dynamics_model": derived} if derived else {})}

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

    @property
    def chase(self):
        """The chase camera (:class:`aprebot_sim.sensors.camera.ChaseCamera`; None without ``chase_camera``)."""
        return self._chase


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
    """An MP4 of the chase camera at ``fps``, written frame by frame (opencv's mp4v encoder).

    A :class:`~aprebot.robot.mission.MissionTap`: on every ``1/(fps·period)``-th tick it adds a
    frame, with (``overlay``) what the robot decided drawn on it — the behaviour, T^L, T, β, the
    planned reflex's mode, choice and best candidates' clearances, and the target's distances
    (text and bars, top left); the target projected through the chase camera twice
    (:func:`aprebot.view.target_layers`): as measured at the tick (magenta, ``target measured
    (camera|lidar)``) and as the forecast the tree acts on (cyan, ``forecast +0.37 s``, joined to
    the measured one by a line), each a circle of its radius with an arrow to where its velocity
    takes it in 0.5 s; and the other tracks faintly — while the chase camera keeps the measured
    target in frame with the robot (:meth:`aprebot_sim.sensors.camera.ChaseCamera.focus`).
    ``last_items`` holds the last frame's drawn target items: (label, (u, v) px, distance m)."""

    def __init__(self, robot: SimRobot, path: str | Path, fps: float, *, overlay: bool = True):
        import cv2  # deferred: only videos need opencv

        self._robot = robot
        self._every = max(1, int(round(1.0 / (fps * robot.control_period_s))))
        self._path = Path(path)
        self._writer = None
        self._cv2 = cv2
        self._fps = 1.0 / (self._every * robot.control_period_s)
        self.overlay = bool(overlay)
        self.frames = 0
        self.target_in_frame = 0  # frames with an engaged target whose measured centre projects inside the image
        self.last_items: list[tuple[str, tuple[int, int], float | None]] = []

    def on_mission_tick(self, tick) -> None:
        """Add a frame on every ``1/(fps·period)``-th tick (``tick.k``), aimed and drawn from ``tick``."""
        if tick.k % self._every:
            return
        from aprebot.view import target_layers, tick_target

        chase = self._robot.chase
        layers = target_layers(tick_target(tick, tick.record))  # measured first: the ball where it is
        if chase is not None:
            chase.focus(layers[0]["p"] if layers else None, layers[0]["r"] if layers else 0.0)
        rgb = self._robot.chase_frame()
        if self.overlay and chase is not None:
            rgb = self._draw(rgb, tick, *chase.view())
        self._write(rgb)

    def _write(self, rgb: np.ndarray) -> None:
        if self._writer is None:
            h, w = rgb.shape[:2]
            fourcc = self._cv2.VideoWriter_fourcc(*"mp4v")
            self._writer = self._cv2.VideoWriter(str(self._path), fourcc, self._fps, (w, h))
            if not self._writer.isOpened():
                self._writer = None
                raise RobotError(f"{self._path}: opencv cannot open an MP4 writer (mp4v)")
        self._writer.write(self._cv2.cvtColor(rgb, self._cv2.COLOR_RGB2BGR))
        self.frames += 1

    def _draw(self, rgb: np.ndarray, tick, world_from_cam: Transform, k) -> np.ndarray:
        """``rgb`` with the decision and the tracks drawn on (RGB colours; a new array)."""
        from aprebot.view import behaviour_rgb, merged_tracks, target_layers, threat_rgb, tick_target

        cv2 = self._cv2
        font = cv2.FONT_HERSHEY_SIMPLEX
        img = np.ascontiguousarray(rgb)
        record = tick.record
        cam_from_world = world_from_cam.inverse()
        faint = img.copy()
        target_id = tick.decision.target_id
        for tr in merged_tracks(record):
            if tr["id"] == target_id:
                continue
            drawn = _project_track(cam_from_world, k, tr["p"], tr["v"], tr["r"])
            if drawn is not None:
                (u, v), r_px, _ = drawn
                cv2.circle(faint, (u, v), r_px, threat_rgb(tr["threat"]), 2, cv2.LINE_AA)
                cv2.putText(faint, f"#{tr['id']}", (u + r_px + 3, v), font, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        img = cv2.addWeighted(faint, 0.45, img, 0.55, 0.0)
        tgt = tick_target(tick, record)
        layers = target_layers(tgt)
        self.last_items = []
        centres = []
        for n, item in enumerate(layers):  # measured (or an older record's target) first, then the forecast
            drawn = _project_track(cam_from_world, k, item["p"], item["v"], item["r"])
            if drawn is None:
                continue
            (u, v), r_px, tip = drawn
            colour, forecast = item["rgb"], item["kind"] == "forecast"
            if n == 0:
                self.target_in_frame += 0 <= u < k.width and 0 <= v < k.height
            elif centres:  # the forecast joined to where the target is now
                cv2.line(img, centres[0], (u, v), colour, 1, cv2.LINE_AA)
            centres.append((u, v))
            cv2.circle(img, (u, v), r_px, colour, 1 if forecast else 2, cv2.LINE_AA)
            if tip is not None:
                cv2.arrowedLine(img, (u, v), tip, colour, 1 if forecast else 2, cv2.LINE_AA, tipLength=0.2)
            text = item["label"] if forecast else f"#{tgt['id']} {item['label']}"
            cv2.putText(img, text, (u + r_px + 4, v + (12 if forecast else -4)), font, 0.45, colour, 1, cv2.LINE_AA)
            self.last_items.append((item["label"], (u, v), item["distance_m"]))
        d = tick.decision
        lines = [f"t {tick.t_s:5.2f} s   {d.behaviour}" + (f"   skill {tick.started}" if tick.started else "")]
        if not layers:
            lines.append("target none")
        else:
            names = {"measured": "measured ", "target": ""}
            lines.append(f"target #{tgt['id']} ({tgt['source']}): " + ",  ".join(
                names.get(it["kind"], it["label"] + " ") + ("?" if it["distance_m"] is None else f"{it['distance_m']:.2f}")
                + " m" for it in layers))
        plan = d.reflex_plan
        if plan:  # the planned reflex: what it is doing, and the best candidates' predicted clearances
            head = plan.get("mode", "") + (f" {plan['choice']}" if plan.get("choice") else "")
            best = list((plan.get("candidates") or {}).items())[:2]
            lines.append(f"plan {head}" + "".join(f"  {n} {c:+.2f}m" for n, c in best))
        bars = (("T^L", d.threat_lidar, (214, 39, 40)), ("T", d.threat, (255, 127, 14)), ("beta", d.beta, (31, 119, 180)))
        width = max([396] + [cv2.getTextSize(text, font, 0.5, 1)[0][0] + 30 for text in lines])
        panel = img[4:4 + 22 * (len(lines) + len(bars)) + 6, 4:4 + width]
        panel[:] = (0.35 * panel).astype(np.uint8)  # a dark box the text reads on
        cv2.rectangle(img, (8, 10), (18, 22), behaviour_rgb(d.behaviour), -1)
        for i, text in enumerate(lines):
            cv2.putText(img, text, (24 if i == 0 else 10, 22 + 22 * i), font, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        for j, (name, value, colour) in enumerate(bars):
            y = 22 + 22 * (len(lines) + j)
            x = float(np.clip(value, 0.0, 1.0)) if np.isfinite(value) else 0.0
            cv2.putText(img, f"{name} {value:4.2f}", (10, y), font, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
            cv2.rectangle(img, (110, y - 11), (110 + 140, y - 1), (90, 90, 90), 1)
            cv2.rectangle(img, (110, y - 11), (110 + int(round(140 * x)), y - 1), colour, -1)
        return img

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


def _project_track(cam_from_world: Transform, k, p, v, r: float, ahead_s: float = 0.5):
    """A track at ``p`` (3,) m with velocity ``v`` m/s and radius ``r`` m seen through a camera
    (``cam_from_world``, intrinsics ``k``): ((u, v) px of its centre, its radius in px, the
    pixel it reaches in ``ahead_s`` or None), or None when it is behind the camera."""
    pc = cam_from_world.apply(np.asarray(p, dtype=float))
    if pc[2] <= 0.05:
        return None
    uv = k.project(pc[None, :])[0]
    if not np.all(np.isfinite(uv)) or np.any(np.abs(uv) > 1e5):
        return None
    r_px = int(max(3, min(2000, round(k.fx * max(float(r), 0.03) / pc[2]))))
    ahead = cam_from_world.apply(np.asarray(p, dtype=float) + ahead_s * np.asarray(v, dtype=float))
    tip = None
    if ahead[2] > 0.05 and float(np.linalg.norm(np.asarray(v, dtype=float))) > 0.05:
        t_uv = k.project(ahead[None, :])[0]
        if np.all(np.isfinite(t_uv)) and np.all(np.abs(t_uv) < 1e5):
            tip = (int(round(t_uv[0])), int(round(t_uv[1])))
    return (int(round(uv[0])), int(round(uv[1]))), r_px, tip
