"""``aprebot run --record``: the run as one MCAP file that Foxglove opens as is.

Channels (:mod:`aprebot.record.topics`): the raw sensor frames the mission consumed, as the ROS 2
drivers publish them — ``sensor_msgs/msg/PointCloud2`` (Livox layout), colour ``Image`` (rgb8),
aligned depth ``Image`` (32FC1, m: the dtype the perception read), ``CameraInfo``,
``nav_msgs/msg/Odometry`` — the ``geometry_msgs/msg/Twist`` sent, ``/tf`` (odom → base_link) and
``/tf_static`` (the sensor mounts from config), the depth masks (mono16 label image), and the
decisions: ``/aprebot/tick``, one ``aprebot_msgs/msg/Tick`` per control tick
(:mod:`aprebot.record.tick_msg`: the tick's record, :attr:`aprebot.robot.tick.MissionTick.record` —
tracks with positions, velocities, radius and threat, the target, β, the behaviour, the tree's
status). Every channel is CDR with its ``ros2msg`` schema, so readers that register types from
the file (rosbags' ``AnyReader``, Foxglove, the ROS 2 bag tooling) decode all of it; the live
Foxglove server (:mod:`aprebot.view.foxglove_live`) sends the same messages (:class:`TickEncoder`).
Every message's log time is the tick that consumed it (robot clock), its publish time the sensor
stamp; a frame is written only on the tick that consumed it, so replay can hand each to
perception on the same tick. The file's ``aprebot`` metadata holds the config, the tree and
the method, so replay runs the same controller.

Chunks are lz4-compressed (``compression``) and written as they fill (``chunk_size``), so a
run that dies keeps all but its last chunk; the reader reads a truncated file up to the cut.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from pathlib import Path

from aprebot.core.log import get_logger
from aprebot.record import topics as T
from aprebot.record.tick import TICK_FORMAT

__all__ = ["McapRecorder", "RecordError", "TickEncoder", "TickWorker", "channel_types", "tick_item", "run_meta"]


class RecordError(RuntimeError):
    """A recording cannot be written (path, missing extra)."""


def run_meta(config, tree: str | None, method: str, perception: str | None, control_period_s: float,
             **extra) -> dict:
    """The ``aprebot`` metadata of a recording: what replay needs to run the same controller
    (the resolved config as YAML, the tree's path and text, method, perception, control period)
    and ``extra`` (scenario, seed, source)."""
    import yaml

    import aprebot

    meta = {"config_yaml": yaml.safe_dump(config.to_dict(), sort_keys=False), "method": method,
            "perception": perception or "", "control_period_s": repr(float(control_period_s)),
            "aprebot_version": getattr(aprebot, "__version__", ""), "tick_format": str(TICK_FORMAT)}
    if tree:
        meta["tree_path"] = str(Path(tree).resolve())
        try:
            meta["tree_yaml"] = Path(tree).read_text()
        except OSError:
            pass
        based = extended_tree_files(tree)
        if based:
            meta["tree_extends_yaml"] = json.dumps(based)
    meta.update({k: str(v) for k, v in extra.items()})
    return meta


def extended_tree_files(tree) -> dict[str, str]:
    """The files the tree file ``tree`` ``extends`` (directly or through one another), each by its
    path relative to the tree file's folder, with its text; empty when it extends none or the
    chain has a problem (the recording then keeps the tree file alone, and loading the tree
    reports the problem)."""
    from aprebot.decision.tree.loader import tree_files

    chain = tree_files(tree)
    root = Path(tree).resolve().parent
    try:
        return {os.path.relpath(Path(f).resolve(), root): Path(f).read_text() for f in chain[1:]}
    except (OSError, UnicodeDecodeError):
        return {}


def _ns(t_s: float) -> int:
    return max(0, int(round(float(t_s) * 1e9)))


def channel_types() -> dict[str, tuple[str, str]]:
    """topic → (ROS 2 message type, its ``ros2msg`` schema text) of every channel of a recording
    (and of the live Foxglove server): :data:`aprebot.record.topics.ROS_TYPES` and the tick's
    ``aprebot_msgs/msg/Tick``."""
    from aprebot.record import tick_msg
    from aprebot.ros import convert

    out = {topic: (typename, convert.msgdef(typename)) for topic, typename in T.ROS_TYPES.items()}
    out[T.TICK] = (tick_msg.TICK_TYPE, tick_msg.tick_msgdef())
    return out


class TickWorker:
    """``handle(item)`` for each item :meth:`put`, on a thread of its own (``threaded``; an
    exception there goes to ``on_error(exc)``, and the thread goes on) or at once on the caller's
    (an exception propagates). :meth:`close` lets the thread finish what is queued, then stops it.
    The taps' converter: the recorder's writer and the live Foxglove server's."""

    def __init__(self, handle, on_error, *, name: str, maxsize: int, threaded: bool = True):
        self._handle, self._on_error = handle, on_error
        self.maxsize = int(maxsize)
        self._queue = queue.Queue(maxsize=self.maxsize) if threaded else None
        self._thread = None
        if threaded:
            self._thread = threading.Thread(target=self._run, name=name, daemon=True)
            self._thread.start()

    def full(self) -> bool:
        """Whether a blocking :meth:`put` would wait now (never without a thread)."""
        return self._queue is not None and self._queue.full()

    def put(self, item, *, block: bool = True) -> bool:
        """Hand ``item`` over; False when the queue is full and ``block`` is False (not taken)."""
        if self._queue is None:
            self._handle(item)
        elif block:
            self._queue.put(item)
        else:
            try:
                self._queue.put_nowait(item)
            except queue.Full:
                return False
        return True

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._handle(item)
            except Exception as exc:  # noqa: BLE001 — the tap decides: reported later, or logged once
                self._on_error(exc)

    def close(self) -> None:
        """Finish what is queued and stop the thread (idempotent)."""
        if self._thread is not None:
            self._queue.put(None)  # after everything queued: the thread drains, then stops
            self._thread.join()
            self._thread = None


def tick_item(tick) -> tuple:
    """What only tick ``tick`` can give, read on the control thread (the next tick overwrites
    perception's insides): ``(t_s, odom, lidar, rgbd, mask, command, record)`` for
    :meth:`TickEncoder.messages` (the tick's depth masks and its record, as it holds them)."""
    return (tick.t_s, tick.odom, tick.lidar, tick.rgbd, tick.masks, tick.command, tick.record)


class TickEncoder:
    """A tick's messages as CDR bytes: :meth:`messages` yields ``(topic, data, log ns, publish
    ns)`` for each (``/tf_static`` of ``rig`` once, before the first tick's; none while ``rig``
    is None). Log time: the tick (robot clock); publish time: the sensor stamp."""

    def __init__(self, rig):
        from aprebot.record import tick_msg
        from aprebot.ros import convert

        self._cv, self._tick, self.rig = convert, tick_msg, rig
        self._wrote_static = False

    def resend_static(self) -> None:
        """Send ``/tf_static`` again with the next tick (a live client that connected later)."""
        self._wrote_static = False

    def _cdr(self, topic: str, msg) -> bytes:
        return self._cv.serialize(msg, T.ROS_TYPES[topic])

    def messages(self, t_s, odom, lidar, rgbd, mask, command, record, wanted=None):
        """The messages of one tick (:func:`tick_item`'s tuple); ``wanted`` (a set of topics)
        leaves the others out, unconverted."""
        cv, now = self._cv, _ns(t_s)

        def want(topic):
            return wanted is None or topic in wanted

        if not self._wrote_static and self.rig is not None and want(T.TF_STATIC):
            yield T.TF_STATIC, self._cdr(T.TF_STATIC, cv.tf_static(self.rig, t_s)), now, now
            self._wrote_static = True
        if odom is not None:
            stamp = _ns(odom.t_s)
            if want(T.ODOM):
                yield T.ODOM, self._cdr(T.ODOM, cv.odometry_to_msg(odom)), now, stamp
            if want(T.TF):
                yield T.TF, self._cdr(T.TF, cv.odometry_to_tf(odom)), now, stamp
        if lidar is not None and want(T.LIDAR):
            yield T.LIDAR, self._cdr(T.LIDAR, cv.lidar_to_pointcloud2(lidar)), now, _ns(lidar.t_s)
        if rgbd is not None:
            stamp = _ns(rgbd.t_s)
            if want(T.COLOR) or want(T.DEPTH) or want(T.CAMERA_INFO):
                image, depth, info = cv.rgbd_to_messages(rgbd)
                for topic, msg in ((T.COLOR, image), (T.DEPTH, depth), (T.CAMERA_INFO, info)):
                    if want(topic):
                        yield topic, self._cdr(topic, msg), now, stamp
            if mask is not None and want(T.MASKS):
                yield T.MASKS, self._cdr(T.MASKS, cv.labels_to_image(mask, rgbd.t_s)), now, stamp
        if want(T.CMD):
            yield T.CMD, self._cdr(T.CMD, cv.command_to_twist(command)), now, now
        if want(T.TICK):
            yield T.TICK, self._tick.tick_to_cdr(record), now, now


class McapRecorder:
    """A :class:`~aprebot.robot.mission.MissionTap` writing ``path`` (a context manager: the file
    is finished on exit, however the run ends). ``meta`` (str → str) goes into the file's
    ``aprebot`` metadata record; ``rig`` gives ``/tf_static``."""

    def __init__(self, path: str | Path, rig, *, meta: dict | None = None, compression: str = "lz4",
                 chunk_size: int = 1 << 20, threaded: bool = True, queue_ticks: int = 100):
        try:
            from mcap.writer import CompressionType, Writer

            self._encoder = TickEncoder(rig)
            types = channel_types()
        except ImportError as exc:
            raise RecordError(f"recording needs the ros extra ({exc}): pip install 'aprebot[ros]'") from None
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "wb")
        except OSError as exc:
            raise RecordError(f"{self.path}: cannot write the recording ({exc.strerror or exc})") from None
        kinds = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
        if compression not in kinds:
            raise RecordError(f"recording compression must be one of {', '.join(kinds)}, found {compression!r}")
        self._w = Writer(self._f, chunk_size=chunk_size, compression=kinds[compression])
        self._w.start(profile="ros2", library="aprebot")
        self._channels: dict[str, int] = {}
        schemas: dict[str, int] = {}
        for topic, (typename, msgdef) in types.items():
            if typename not in schemas:
                schemas[typename] = self._w.register_schema(name=typename, encoding="ros2msg", data=msgdef.encode())
            self._channels[topic] = self._w.register_channel(topic=topic, message_encoding="cdr",
                                                             schema_id=schemas[typename])
        self._seq = {topic: 0 for topic in self._channels}
        self.meta = {k: str(v) for k, v in (meta or {}).items()}
        self.meta.setdefault("tick_format", str(TICK_FORMAT))
        self._w.add_metadata("aprebot", self.meta)
        self.bytes_by_topic: dict[str, int] = {}
        self.ticks = 0
        self.wall_s = 0.0  # time spent recording (s of wall clock)
        self.writer_s = 0.0  # time the writer spent converting and writing (s of wall clock)
        self._closed = False
        self._error: str | None = None
        self._warned_full = False
        self._worker = TickWorker(self._write_item, self._failed, name="aprebot-mcap-writer", maxsize=queue_ticks,
                                  threaded=threaded)

    # -- writing ---------------------------------------------------------------------------------
    def _write(self, topic: str, data: bytes, log_ns: int, publish_ns: int) -> None:
        self._w.add_message(channel_id=self._channels[topic], log_time=log_ns, data=data,
                            publish_time=publish_ns, sequence=self._seq[topic])
        self._seq[topic] += 1
        self.bytes_by_topic[topic] = self.bytes_by_topic.get(topic, 0) + len(data)

    def on_mission_tick(self, tick) -> None:
        """Take tick ``tick``: what only this tick can give (the decisions, the tree's status,
        perception's insides, which the next tick overwrites) is read now, on the control
        thread; the conversion to ROS 2 messages, serialisation, compression and the file are the
        writer thread's (``threaded``), so the control loop pays ~0.2 ms. The queue is bounded:
        a writer that falls behind slows the loop down (logged once) rather than lose data."""
        if self._error is not None:
            raise RecordError(f"{self.path}: the recording failed: {self._error}")
        start = time.perf_counter()
        item = tick_item(tick)
        if self._worker.full() and not self._warned_full:
            self._warned_full = True
            get_logger("aprebot.record").warning("recorder_behind", path=str(self.path), queued=self._worker.maxsize,
                                                 action="the control loop waits for the writer (nothing dropped)")
        self._worker.put(item)
        self.ticks += 1
        self.wall_s += time.perf_counter() - start

    def _write_item(self, item) -> None:
        if self._error is None:  # after a failure nothing more is written (reported on the next tick and at close)
            self._write_tick(*item)

    def _failed(self, exc: Exception) -> None:
        self._error = f"{type(exc).__name__}: {exc}"

    def _write_tick(self, t_s, odom, lidar, rgbd, mask, command, record) -> None:
        start = time.perf_counter()
        for topic, data, log_ns, publish_ns in self._encoder.messages(t_s, odom, lidar, rgbd, mask, command, record):
            self._write(topic, data, log_ns, publish_ns)
        self.writer_s += time.perf_counter() - start

    # -- closing ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the file (summary, index, footer); idempotent."""
        if self._closed:
            return
        self._closed = True
        self._worker.close()  # after everything queued: the writer drains, then stops
        try:
            self._w.finish()
        finally:
            self._f.close()
        get_logger("aprebot.record").info("recorded", path=str(self.path), ticks=self.ticks,
                                          mb=round(self.path.stat().st_size / 1e6, 2),
                                          loop_ms_per_tick=round(1e3 * self.wall_s / max(1, self.ticks), 3),
                                          writer_ms_per_tick=round(1e3 * self.writer_s / max(1, self.ticks), 3))
        if self._error is not None:
            raise RecordError(f"{self.path}: the recording failed: {self._error} (what came before is in the file)")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

