"""``aprebot replay FILE.mcap``: perception and the tree run offline on a recording.

:class:`RecordingRobot` is a :class:`~aprebot.robot.interface.Robot` that plays a recording
back: the mission loop (:func:`aprebot.robot.mission.run_mission`, the same code as a live run)
ticks on the recorded stamps and gets, at each tick, the frames that tick consumed. Which tick a
frame belongs to is its log time (APREBot's recorder logs a frame at the tick that consumed it);
for a bag recorded elsewhere the ticks are laid on the control period from the first odometry,
and each frame goes to the first tick at or after its log time (newest first: an older frame not
yet handed out is dropped, as a live driver queue of one would). The exact robot-clock stamps of
APREBot's own recordings (``stamps`` of each tick) replace the nanosecond-rounded header stamps,
so a simulator recording replays to the same decisions, tick for tick. Commands are collected,
never sent anywhere.
"""

from __future__ import annotations

from dataclasses import replace

from aprebot.core.frames import SensorRig, VelocityCommand
from aprebot.core.physics import CONTROL_PERIOD_S
from aprebot.record.reader import RecordingError
from aprebot.robot.interface import NO_SKILL, Robot, SkillState

__all__ = ["RecordingRobot", "ReplayError"]


#: The most ticks laid on a bag without APREBot ticks (11 h at 50 Hz): its stamps are not trusted.
MAX_TICKS = 2_000_000


class ReplayError(ValueError):
    """A recording replay cannot use (no odometry, nothing to tick on)."""


class RecordingRobot(Robot):
    """A recording behind the robot interface. ``rig`` is the sensor rig to report (the
    recording's own when it has one, else the config's); ``control_period_s`` the tick period
    for bags without APREBot ticks."""

    def __init__(self, recording, rig: SensorRig, *, control_period_s: float = CONTROL_PERIOD_S):
        self._rig = rig
        self.control_period_s = float(control_period_s)
        self.recording = recording
        self.sent: list[VelocityCommand] = []
        self.counts = {"lidar_frames": 0, "rgbd_frames": 0, "odometry": 0, "dropped_frames": 0}
        ticks = recording.ticks()
        self.ticks = ticks
        self._stream = recording.messages({"lidar", "rgbd", "odom"})
        self._next = None  # a message read ahead of the current tick
        self._odom = None
        self._lidar = self._rgbd = None
        if ticks:
            self._times_ns = [int(round(float(t["t"]) * 1e9)) for t in ticks]
            self._times_s = [float(t["t"]) for t in ticks]
        else:
            first = None
            for m in recording.messages({"odom"}):
                first = m.log_time_ns
                break
            last = None
            for m in recording.messages({"odom", "lidar"}):
                last = m.log_time_ns
            if first is None:
                raise ReplayError(f"{recording.path}: no odometry in the recording (topic {_topic(recording, 'odom')}); "
                                  "perception needs the robot's pose")
            n = int((last - first) / (self.control_period_s * 1e9)) + 1
            if n > MAX_TICKS:
                raise ReplayError(f"{recording.path}: its odometry and LiDAR span {(last - first) / 1e9:.0f} s "
                                  f"of robot time, {n} ticks; replay reads at most {MAX_TICKS}")
            self._times_ns = [first + int(round(k * self.control_period_s * 1e9)) for k in range(n)]
            self._times_s = [ns / 1e9 for ns in self._times_ns]
        if not self._times_ns:
            raise ReplayError(f"{recording.path}: nothing to replay (no ticks and no odometry)")
        self._k = 0
        self._after_send = False
        self._load()

    @property
    def duration_s(self) -> float:
        """The robot time (s) the replay covers: its number of ticks × the control period."""
        return len(self._times_ns) * self.control_period_s

    @property
    def n_ticks(self) -> int:
        return len(self._times_ns)

    # -- playback ------------------------------------------------------------------------------
    def _load(self) -> None:
        """Read the frames of tick ``_k`` (those logged at or before its time not yet handed out)."""
        if self._k >= len(self._times_ns):
            return
        now = self._times_ns[self._k]
        stamps = self.ticks[self._k].get("stamps", {}) if self.ticks else {}
        lidar = rgbd = None
        while True:
            m = self._next
            if m is None:
                m = next(self._stream, None)
                if m is None:
                    break
            if m.log_time_ns > now:
                self._next = m
                break
            self._next = None
            if m.role == "odom":
                self._odom = _exact(m.value, stamps.get("odom"))
                self.counts["odometry"] += 1
            elif m.role == "lidar":
                self.counts["dropped_frames"] += lidar is not None
                lidar = m.value
            elif m.role == "rgbd":
                self.counts["dropped_frames"] += rgbd is not None
                rgbd = m.value
        if lidar is not None:
            lidar = _exact(lidar, stamps.get("lidar"))
            self.counts["lidar_frames"] += 1
        if rgbd is not None:
            rgbd = _exact(rgbd, stamps.get("rgbd"))
            self.counts["rgbd_frames"] += 1
        self._lidar, self._rgbd = lidar, rgbd

    # -- the Robot interface ---------------------------------------------------------------------
    @property
    def rig(self) -> SensorRig:
        return self._rig

    def now_s(self) -> float:
        k = min(self._k, len(self._times_s) - 1)
        return self._times_s[k] if self._k < len(self._times_s) else self._times_s[-1] + self.control_period_s

    def odometry(self):
        return self._odom

    def lidar(self):
        frame, self._lidar = self._lidar, None
        return frame

    def rgbd(self):
        frame, self._rgbd = self._rgbd, None
        return frame

    def send(self, command: VelocityCommand) -> None:
        self.sent.append(command)
        self._after_send = True

    def skill_state(self) -> SkillState:
        if not self.ticks or self._k >= len(self.ticks):
            return NO_SKILL
        tick = self.ticks[self._k]
        active = tick.get("skill_after" if self._after_send else "skill_before", False)
        return SkillState(True, tick.get("skill") or "recorded", 0.0) if active else NO_SKILL

    supports_skills = True  # the recorded robot's skill state is replayed, whatever it was

    def finish(self) -> None:
        """Read the rest of the recording (frames after the last tick are counted as dropped), so
        that what is wrong with its end (a cut file) is counted too."""
        for m in self._stream:
            self.counts["dropped_frames"] += m.role != "odom"

    def wait_tick(self) -> None:
        self._k += 1
        self._after_send = False
        self._load()


def _exact(frame, stamp):
    """``frame`` with its stamp replaced by the recorded exact one when they agree (< 1 µs)."""
    if not isinstance(stamp, (int, float)) or not abs(float(stamp) - frame.t_s) <= 1e-6:
        return frame
    return replace(frame, t_s=float(stamp))


def _topic(recording, role: str) -> str:
    return next((t for t, r in recording._roles.items() if r == role), role)


def recorded_setup(recording, out_dir, *, config_files=(), sets=(), tree=None):
    """``(config, tree path)`` for replaying ``recording``: the recorded config (written to
    ``out_dir/recorded_config.yaml``) under any ``config_files`` and ``sets``, and ``tree`` or
    else the recorded tree (the recorded path when its text is unchanged, otherwise the recorded
    text written to ``out_dir/recorded_tree.yaml``). A bag without APREBot metadata gets the
    default config and tree."""
    from pathlib import Path

    from aprebot.config import load_config

    out = Path(out_dir)
    meta = recording.meta
    files = []
    if meta.get("config_yaml"):
        out.mkdir(parents=True, exist_ok=True)
        recorded = out / "recorded_config.yaml"
        recorded.write_text(meta["config_yaml"])
        files.append(str(recorded))
    cfg = load_config(files=files + list(config_files), sets=list(sets))
    if tree is None and meta.get("tree_yaml"):
        path = Path(meta.get("tree_path", ""))
        based = _recorded_bases(meta)
        if _same_text(path, meta["tree_yaml"]) and all(_same_text(path.parent / n, v) for n, v in based.items()):
            tree = str(path)
        else:
            tree = str(_write_recorded_tree(out, meta["tree_yaml"], based))
    return cfg, tree


def _recorded_bases(meta) -> dict[str, str]:
    """The recorded files the tree extends (name relative to the tree file → text), {} if none;
    a damaged entry is a :class:`~aprebot.record.reader.RecordingError` naming it."""
    import json

    raw = meta.get("tree_extends_yaml")
    if not raw:
        return {}
    try:
        based = json.loads(raw)
    except ValueError as exc:
        raise RecordingError(f"the recording's tree_extends_yaml is not JSON: {exc}") from None
    if not isinstance(based, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in based.items()):
        raise RecordingError("the recording's tree_extends_yaml must map file names to their text")
    return based


def _write_recorded_tree(out, text: str, based: dict[str, str]):
    """The recorded tree file and the files it extends, written under ``out/recorded_tree/`` with
    the relative names the files use (nested as deep as their ``..`` need); the tree file's path.
    A name that is absolute is refused (:class:`~aprebot.record.reader.RecordingError`)."""
    from pathlib import Path, PurePosixPath

    names = [PurePosixPath(n.replace("\\", "/")) for n in based]
    if any(n.is_absolute() for n in names):
        raise RecordingError("the recorded tree extends a file by an absolute path; replay it with --tree")
    if not based:
        Path(out).mkdir(parents=True, exist_ok=True)
        main = Path(out) / "recorded_tree.yaml"
        main.write_text(text)
        return main
    depth = max(sum(1 for part in n.parts if part == "..") for n in names)
    home = Path(out) / "recorded_tree" / Path(*(["d"] * depth)) if depth else Path(out) / "recorded_tree"
    home.mkdir(parents=True, exist_ok=True)
    main = home / "recorded_tree.yaml"
    main.write_text(text)
    for name, body in based.items():
        dest = (home / name).resolve()
        if Path(out).resolve() not in dest.parents:
            raise RecordingError(f"the recorded tree extends {name!r}, outside the replay's folder")
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(body)
    return main


def _same_text(path, text: str) -> bool:
    """Whether the file ``path`` (named by a recording: not trusted) holds exactly ``text``; a
    file of another size is not read."""
    try:
        return path.is_file() and path.stat().st_size == len(text.encode()) and path.read_text() == text
    except (OSError, UnicodeDecodeError, ValueError):
        return False


def control_period_of(meta: dict) -> float:
    """The recording's control period (s): its ``control_period_s`` when a number within
    0.001–1 s, else the control period :data:`aprebot.core.physics.CONTROL_PERIOD_S`."""
    try:
        period = float(meta.get("control_period_s") or CONTROL_PERIOD_S)
    except (TypeError, ValueError):
        return CONTROL_PERIOD_S
    return period if 0.001 <= period <= 1.0 else CONTROL_PERIOD_S


def compare_decisions(recorded: list[dict], replayed: list, digits: int = 6) -> dict:
    """How many ticks' decisions (behaviour, target, β, command, skill) differ between the
    recording's ticks and the replay's decisions, and the first that does."""
    n = min(len(recorded), len(replayed))
    differ, first = 0, None
    for k in range(n):
        a = recorded[k].get("decision") or {}
        b = replayed[k].to_json(digits)
        if any(a.get(f) != b.get(f) for f in ("behaviour", "target_id", "beta", "yaw_rate", "v_cmd", "skill")):
            differ += 1
            if first is None:
                first = {"tick": k, "t": recorded[k]["t"], "recorded": a, "replayed": b}
    return {"compared": n, "differ": differ, "first_difference": first,
            "length_recorded": len(recorded), "length_replayed": len(replayed)}


def replay_recording(recording, out_dir, config, tree, *, method: str = "aprebot", perception: str | None = None,
                     progress=None) -> dict:
    """Run ``method`` (perception and the tree, or a baseline) on ``recording`` through the
    mission loop; write ``out_dir/log.jsonl`` and ``perception.jsonl`` (the formats of ``aprebot
    run``). Returns the summary: ticks, robot time, wall time, speed (× real time), frames
    consumed, the recording's problems, and the comparison with the recorded decisions."""
    import time
    from pathlib import Path

    from aprebot.core.frames import rig_from_config
    from aprebot.methods import build_method
    from aprebot.robot.mission import run_mission

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rig = recording.rig_with(rig_from_config(config))
    period = control_period_of(recording.meta)
    robot = RecordingRobot(recording, rig, control_period_s=period)
    source, controller = build_method(method, config, rig, perception=perception, tree=tree)
    start = time.perf_counter()
    result = run_mission(robot, source, controller, robot.duration_s,
                         stale_odometry_s=config.mission.stale_odometry_s,
                         log_path=out / "log.jsonl", replay_path=out / "perception.jsonl", progress=progress)
    wall = time.perf_counter() - start
    robot.finish()
    summary = {"recording": str(recording.path), "out": str(out), "method": method, "tree": tree,
               "ticks": result.ticks, "robot_s": round(result.sim_s, 3), "wall_s": round(wall, 3),
               "speed_x_realtime": round(result.sim_s / wall, 2) if wall > 0 else None,
               "frames": dict(robot.counts), "counters": {k: v for k, v in result.counters.items() if v},
               "problems": dict(recording.problems)}
    if recording.problems.get("corrupt_chunk") or recording.problems.get("corrupt"):
        summary["damaged"] = True  # parts of the file were skipped: the replay is partial
    if robot.ticks:
        summary["decisions"] = compare_decisions(robot.ticks, result.log.decisions)
    return summary
