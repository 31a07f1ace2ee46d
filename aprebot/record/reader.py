"""Reading recordings: APREBot's own MCAP files, and real bags — a rosbag2 folder (sqlite3 or
MCAP storage) or a ROS 1 ``.bag`` (read through ``rosbags``; convert other formats with
``rosbags-convert``).

:func:`open_recording` checks the file and reads its metadata; :meth:`Recording.messages`
streams the messages in file order, decoded into the runtime's frames by role (``lidar``
:class:`~aprebot.core.frames.LidarFrame`, ``rgbd`` :class:`~aprebot.core.frames.RGBDFrame` once
its colour, depth and camera info of one stamp have all come, ``odom``
:class:`~aprebot.core.frames.Odometry`, ``cmd`` :class:`~aprebot.core.frames.VelocityCommand`,
``masks`` (H, W) uint16, ``tick`` dict — the ``aprebot_msgs/msg/Tick`` of the recording, or the
JSON object of one made before the tick was a ROS 2 message —, ``tf_static`` the message). Problems never raise past
the start: a truncated file is read up to the cut, a damaged chunk of an MCAP file is skipped by
the summary's chunk index (``corrupt_chunk``; :mod:`aprebot.record.mcap_scan`), and messages on
unknown topics, in an encoding other than CDR / JSON, that fail to decode or go back in time on
their topic are skipped — each kind counted in :attr:`Recording.problems` and logged once.
"""

from __future__ import annotations

import json
import math
import struct
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Iterator, NamedTuple

from aprebot.core.log import get_logger
from aprebot.record import topics as T
from aprebot.record.topics import TICK_TYPE

__all__ = ["RecordingError", "RecordedMessage", "Recording", "open_recording"]


class RecordingError(ValueError):
    """A recording that cannot be read at all; the message names the file and the problem."""


class RecordedMessage(NamedTuple):
    """One decoded message: its ``role`` (lidar, rgbd, odom, cmd, masks, tick, tf_static), the
    ``topic`` it came on, its log time (ns: the tick that consumed it, for APREBot's files) and
    the decoded ``value``."""

    role: str
    topic: str
    log_time_ns: int
    value: object


_ROLES_OWN = {**{topic: role for role, topic in T.SENSOR_TOPICS.items()},
              T.CMD: "cmd", T.MASKS: "masks", T.TICK: "tick", T.TF_STATIC: "tf_static"}
#: role → its message type (from the own topic of that role), for topics a bag names otherwise
_ROLE_TYPES = {role: T.ROS_TYPES[topic] for topic, role in _ROLES_OWN.items() if topic in T.ROS_TYPES}
_IGNORED = {T.TF}  # known, not needed by replay


def _mcap_magic(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(8) == b"\x89MCAP0\r\n"


class Recording:
    """One recording (use :func:`open_recording`). ``topics`` maps a role to the topic read for
    it (defaults: :data:`aprebot.record.topics.SENSOR_TOPICS`; a real bag may use others)."""

    def __init__(self, path: Path, kind: str, topics: dict[str, str] | None = None):
        self.path = path
        self.kind = kind  # 'mcap' or 'rosbags'
        roles = dict(_ROLES_OWN)
        for role, topic in (topics or {}).items():
            roles = {t: r for t, r in roles.items() if r != role}
            roles[topic] = role
        self._roles = roles
        self.problems: Counter = Counter()
        self._counting = True
        self._warned: set[str] = set()
        self.meta: dict[str, str] = {}
        self._summary = False  # not read yet; then the McapSummary, or None
        self.log = get_logger("aprebot.record")
        if kind == "mcap":
            self._read_meta()

    # -- problems --------------------------------------------------------------------------------
    def _problem(self, kind: str, detail: str, n: int = 1) -> None:
        if not self._counting:  # a side pass (ticks, rig) reads what the main pass counts
            return
        self.problems[kind] += n
        if kind not in self._warned:
            self._warned.add(kind)
            self.log.warning("recording_problem", file=str(self.path), problem=kind, detail=detail,
                             action="skipped and counted; later ones are counted, not logged")

    # -- MCAP ------------------------------------------------------------------------------------
    def _records(self):
        """The data section's records (:func:`aprebot.record.mcap_scan.scan_records`: a damaged
        chunk is skipped by the summary's chunk index and counted, a cut file read up to the cut)."""
        from aprebot.record.mcap_scan import read_summary, scan_records

        with open(self.path, "rb") as f:
            size = f.seek(0, 2)
            if self._summary is False:  # read once
                self._summary = read_summary(f, size)
            yield from scan_records(f, size, self._problem, self._summary)

    def _read_meta(self) -> None:
        from mcap.records import Message, Metadata

        self._counting = False  # the main pass counts what is wrong
        try:
            for rec in self._records():
                if isinstance(rec, Metadata) and rec.name == "aprebot":
                    self.meta = {str(k): str(v) for k, v in rec.metadata.items()}
                    return
                if isinstance(rec, Message):
                    return
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot read it ({exc.strerror or exc})") from None
        finally:
            self._counting = True

    def _raw_mcap(self) -> Iterator[tuple[str, str, str, int, bytes]]:
        """(topic, schema name, message encoding, log time ns, data) in file order."""
        from mcap.records import Channel, Message, Schema

        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, int, str]] = {}
        for rec in self._records():
            # an id is defined once (MCAP requires repeats to be identical): a different
            # redefinition — damage that happens to parse — does not replace the first
            if isinstance(rec, Schema):
                if schemas.setdefault(rec.id, rec.name) != rec.name:
                    self._problem("conflicting_record", f"schema {rec.id} redefined as {rec.name[:40]!r}; ignored")
            elif isinstance(rec, Channel):
                ch = (rec.topic, rec.schema_id, rec.message_encoding)
                if channels.setdefault(rec.id, ch) != ch:
                    self._problem("conflicting_record", f"channel {rec.id} redefined as {rec.topic[:40]!r}; ignored")
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    self._problem("unknown_channel", f"message on channel {rec.channel_id}, never declared")
                    continue
                topic, sid, enc = ch
                yield topic, schemas.get(sid, ""), enc, rec.log_time, rec.data

    # -- rosbags (rosbag2 folders, ROS 1 bags) -----------------------------------------------------
    def _raw_rosbags(self):
        from rosbags.highlevel import AnyReader

        try:
            with AnyReader([self.path]) as reader:
                for conn, stamp, raw in reader.messages():
                    try:
                        msg = reader.deserialize(raw, conn.msgtype)
                    except Exception as exc:  # noqa: BLE001
                        self._problem("undecodable", f"{conn.topic}: {type(exc).__name__}: {exc}")
                        continue
                    yield conn.topic, conn.msgtype, "decoded", int(stamp), msg
        except Exception as exc:  # noqa: BLE001
            raise RecordingError(f"{self.path}: rosbags cannot read it ({type(exc).__name__}: {exc})") from None

    # -- decoding --------------------------------------------------------------------------------
    def messages(self, roles: set[str] | None = None) -> Iterator[RecordedMessage]:
        """The recording's messages in file order, decoded (see the module doc); ``roles``
        limits them (e.g. ``{"tick"}``)."""
        from aprebot.ros import convert as cv

        raw = self._raw_mcap() if self.kind == "mcap" else self._raw_rosbags()
        last: dict[str, int] = {}
        pending: dict[int, dict] = {}  # stamp ns -> {color, depth, camera_info} for RGB-D pairing
        want_rgbd = roles is None or "rgbd" in roles
        for topic, typename, enc, log_ns, data in raw:
            role = self._roles.get(topic)
            if role is None:
                if topic not in _IGNORED:
                    self._problem("unknown_topic", f"topic {topic!r} ({typename or 'no schema'}) is not read")
                continue
            if roles is not None and role not in roles and not (want_rgbd and role in ("color", "depth", "camera_info")):
                continue
            if log_ns < last.get(topic, -1):
                self._problem("out_of_order", f"{topic}: log time {log_ns} ns before the previous {last[topic]} ns")
                continue
            last[topic] = log_ns
            try:
                value = self._decode(cv, role, topic, typename, enc, data)
            except (ValueError, KeyError, TypeError, IndexError, AssertionError, OverflowError, RecursionError,
                    struct.error) as exc:
                self._problem("undecodable", f"{topic}: {type(exc).__name__}: {str(exc)[:200]}")
                continue
            if value is None:
                continue
            if role in ("color", "depth", "camera_info"):
                key = cv.stamp_to_ns(value.header.stamp)
                slot = pending.setdefault(key, {})
                slot[role] = value
                if len(slot) == 3:
                    del pending[key]
                    for old in [k for k in pending if k < key]:  # parts whose partners never came
                        self._problem("rgbd_incomplete", f"colour/depth/camera_info of stamp {old} ns not all recorded")
                        del pending[old]
                    try:
                        frame = cv.messages_to_rgbd(slot["color"], slot["depth"], slot["camera_info"])
                    except ValueError as exc:
                        self._problem("undecodable", f"RGB-D frame at {key} ns: {exc}")
                        continue
                    yield RecordedMessage("rgbd", topic, log_ns, frame)
                continue
            yield RecordedMessage(role, topic, log_ns, value)

    def _decode(self, cv, role, topic, typename, enc, data):
        if role == "tick":
            if enc == "json":  # recordings of tick format 1 and 2: one JSON object a tick
                return _tick(json.loads(data))
            if enc == "decoded" and typename == TICK_TYPE:  # a bag read through rosbags
                from aprebot.record.tick_msg import tick_from_msg

                return _tick(tick_from_msg(data))
            if enc != "cdr" or (typename and typename != TICK_TYPE):
                self._problem("wrong_encoding", f"{topic}: encoding {enc!r} of type {typename!r}, expected cdr of "
                                                f"{TICK_TYPE} (or json)")
                return None
            from aprebot.record.tick_msg import tick_from_cdr

            return _tick(tick_from_cdr(data))
        if enc == "decoded":
            msg = data
        else:
            if enc != "cdr":
                self._problem("wrong_encoding", f"{topic}: encoding {enc!r}, expected cdr")
                return None
            expected = _ROLE_TYPES.get(role, "")
            if typename and expected and typename != expected:
                self._problem("wrong_type", f"{topic}: type {typename!r}, expected {expected!r}")
                return None
            msg = cv.deserialize(bytes(data), typename or expected)
        if role == "lidar":
            return cv.pointcloud2_to_lidar(msg)
        if role == "odom":
            return cv.msg_to_odometry(msg)
        if role == "cmd":
            return cv.twist_to_command(msg)
        if role == "masks":
            return cv.image_to_labels(msg)
        return msg  # color, depth, camera_info, tf_static

    def ticks(self) -> list[dict]:
        """The ``/aprebot/tick`` objects in order ([] for a bag recorded elsewhere)."""
        self._counting = False
        try:
            return [m.value for m in self.messages({"tick"})]
        finally:
            self._counting = True

    @property
    def rig(self):
        """The sensor rig: :meth:`rig_with` the default config's rig as the fallback."""
        from aprebot.config import load_config
        from aprebot.core.frames import rig_from_config

        return self.rig_with(rig_from_config(load_config()))

    def rig_with(self, fallback):
        """The sensor rig: the mounts of ``/tf_static`` when recorded, with the intrinsics of the
        first camera info; what is not recorded comes from ``fallback`` (a SensorRig)."""
        from aprebot.ros import convert as cv

        self._counting = False
        try:
            return self._rig(cv, fallback)
        finally:
            self._counting = True

    def _rig(self, cv, fallback):
        tf = info = None
        for m in self.messages({"tf_static"}):
            tf = m.value
            break
        for topic, typename, enc, _, data in (self._raw_mcap() if self.kind == "mcap" else self._raw_rosbags()):
            if self._roles.get(topic) == "camera_info":
                info = data if enc == "decoded" else cv.deserialize(bytes(data), "sensor_msgs/msg/CameraInfo")
                break
        try:
            intr = cv.camera_info_to_intrinsics(info) if info is not None else None
        except ValueError as exc:
            self._counting = True
            self._problem("undecodable", f"camera info: {exc}; the configured intrinsics are used")
            self._counting = False
            intr = None
        if tf is None:
            return fallback if intr is None else replace(fallback, intrinsics=intr)
        return cv.rig_from_tf(tf, intr, fallback)


#: The largest |robot time| (s) a tick may carry: past it, nanoseconds overflow 64 bits.
_MAX_T_S = 1e9 * 9


def _tick(obj) -> dict:
    """A decoded ``/aprebot/tick`` object, checked as far as replay reads it (ValueError)."""
    if not isinstance(obj, dict):
        raise ValueError("a tick message must be a JSON object")
    t = obj.get("t")
    if not (isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) and abs(t) < _MAX_T_S):
        raise ValueError(f"a tick's 't' must be a finite number of seconds, found {str(t)[:40]}")
    stamps = obj.get("stamps", {})
    if not isinstance(stamps, dict) or not all(
            v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))
            for v in stamps.values()):
        raise ValueError("a tick's 'stamps' must be an object of finite numbers")
    if not isinstance(obj.get("decision", {}), dict):
        raise ValueError("a tick's 'decision' must be an object")
    return obj


def open_recording(path: str | Path, topics: dict[str, str] | None = None) -> Recording:
    """The recording at ``path``: an MCAP file, a rosbag2 folder or a ROS 1 ``.bag``. Raises
    :class:`RecordingError` (one line) when it is missing or not a recording; needs ``aprebot[ros]``."""
    p = Path(path)
    try:
        import mcap  # noqa: F401
        import rosbags  # noqa: F401
    except ImportError as exc:
        raise RecordingError(f"reading recordings needs the ros extra ({exc}): pip install 'aprebot[ros]'") from None
    if not p.exists():
        raise RecordingError(f"{p}: no such file or folder")
    if p.is_dir() and not (p / "metadata.yaml").is_file():
        raise RecordingError(f"{p}: a folder, but not a rosbag2 recording (it has no metadata.yaml); give a run.mcap "
                             "file, a rosbag2 folder or a ROS 1 .bag")
    if p.is_dir() or p.suffix == ".bag":
        _probe_rosbags(p)
        return Recording(p, "rosbags", topics)
    if p.stat().st_size == 0:
        raise RecordingError(f"{p}: empty file, not an MCAP recording")
    if not _mcap_magic(p):
        raise RecordingError(f"{p}: not an MCAP file (no MCAP magic at the start); a ROS 1 bag must end in .bag, "
                             "a rosbag2 recording is its folder")
    return Recording(p, "mcap", topics)


def _probe_rosbags(path: Path) -> None:
    """Open and close the bag once, so that one that rosbags cannot read is refused at the start."""
    from rosbags.highlevel import AnyReader

    try:
        with AnyReader([path]):
            pass
    except Exception as exc:  # noqa: BLE001 — rosbags raises its own types for a bad bag
        raise RecordingError(f"{path}: not a readable {'ROS 1 bag' if path.suffix == '.bag' else 'rosbag2 recording'} "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0][:200] if str(exc) else ''})") from None
