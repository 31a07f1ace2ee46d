"""A run served live to Foxglove: the channels of a recording over the Foxglove WebSocket protocol.

:class:`FoxgloveLive` is a :class:`~aprebot.robot.mission.MissionTap` (``aprebot run --foxglove
[PORT]``, ``aprebot go2 run --foxglove [PORT]``) beside the rerun view: it serves, on
``ws://HOST:PORT``, the channels ``aprebot run --record`` writes (:mod:`aprebot.record.writer`:
the sensor frames as ROS 2 messages, ``/tf``, ``/tf_static``, ``/cmd_vel``, the depth masks and
``/aprebot/tick`` as ``aprebot_msgs/msg/Tick``), each CDR with its ``ros2msg`` schema, the same
bytes and log times as the file's. Foxglove connects with *Open connection → Foxglove
WebSocket* and decodes every channel with the schema it is sent; a layout made on a recording
works live, and the other way round.

Only what a client subscribes to is converted (no client: the tap costs a check per tick), and
the conversion runs on a thread of its own, so the control loop pays the tick's description and
a queue put. The queue is short and a live view keeps up or skips: when the thread falls behind,
the tick is dropped (counted in :attr:`FoxgloveLive.dropped`, logged once) rather than slow the
loop. ``/tf_static`` is sent again every second, for clients that connect later.

The ``foxglove`` extra (``foxglove-sdk``) is imported on first use: without it the tap raises
:class:`FoxgloveError`, one line naming the pip command; so does a port that cannot be served.
"""

from __future__ import annotations

import time

from aprebot.core.log import get_logger
from aprebot.record.writer import TickEncoder, TickWorker, channel_types, tick_item

__all__ = ["FoxgloveLive", "FoxgloveError", "import_foxglove", "parse_port", "DEFAULT_PORT", "DEFAULT_HOST",
           "SUBPROTOCOLS"]

#: The port Foxglove's WebSocket data source proposes.
DEFAULT_PORT = 8765
#: Only this machine by default; ``0.0.0.0`` serves every interface (a robot watched from a laptop).
DEFAULT_HOST = "127.0.0.1"
#: The WebSocket subprotocols of the Foxglove protocol (the SDK serves the first).
SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
#: ``/tf_static`` is sent again after this many seconds of robot clock.
STATIC_EVERY_S = 1.0


class FoxgloveError(RuntimeError):
    """The live server cannot run (foxglove-sdk missing, the port cannot be served); one line."""


def import_foxglove():
    """The ``foxglove`` module (foxglove-sdk), or :class:`FoxgloveError` naming the extra."""
    try:
        import foxglove
    except ImportError as exc:
        raise FoxgloveError(f"the live Foxglove server needs foxglove-sdk ({exc}): pip install 'aprebot[foxglove]'") \
            from None
    return foxglove


def parse_port(text, option: str = "--foxglove") -> int:
    """A TCP port 0-65535 (0: any free one) from ``text``; ValueError naming the value otherwise."""
    word = str(text).strip()
    if not word.isdigit() or int(word) > 65535:
        raise ValueError(f"{option} {text!r}: not a port number (give 0-65535; 0 picks a free port; "
                         f"default {DEFAULT_PORT})")
    return int(word)


class FoxgloveLive:
    """The live Foxglove server as a mission tap: ``FoxgloveLive(rig, port=8765)`` serves on
    ``host:port`` (``port`` 0: a free one; :attr:`port` is the one served). A context manager:
    leaving it drains the queue and stops the server. ``rig`` gives ``/tf_static`` (None: set
    :attr:`rig` before the first tick, e.g. once the robot exists);
    ``queue_ticks`` bounds the ticks waiting for the converter thread (``threaded=False``:
    converted on the caller's thread)."""

    def __init__(self, rig, *, port: int = DEFAULT_PORT, host: str = DEFAULT_HOST, name: str = "aprebot",
                 threaded: bool = True, queue_ticks: int = 10):
        fg = import_foxglove()
        self._ctx = fg.Context()
        self._channels = {}
        for topic, (typename, msgdef) in channel_types().items():
            schema = fg.Schema(name=typename, encoding="ros2msg", data=msgdef.encode())
            self._channels[topic] = fg.Channel(topic, schema=schema, message_encoding="cdr", context=self._ctx)
        try:
            self.server = fg.start_server(name=name, host=host, port=int(port), context=self._ctx)
        except Exception as exc:  # noqa: BLE001 — the SDK raises RuntimeError(FoxgloveError: ...) on a bad bind
            raise FoxgloveError(f"--foxglove {port}: cannot serve on {host}:{port} "
                                f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})") from None
        self.host, self.port = host, int(self.server.port)
        self._encoder = TickEncoder(rig)
        self.ticks = 0  # ticks taken
        self.served = 0  # ticks converted and sent (a client was subscribed)
        self.dropped = 0  # ticks dropped: the converter thread was behind
        self.messages = 0  # messages sent
        self.wall_s = 0.0  # the control loop's time in the tap (s of wall clock)
        self.writer_s = 0.0  # the converter thread's time (s of wall clock)
        self._static_t: float | None = None
        self._error: str | None = None
        self._closed = False
        self._worker = TickWorker(lambda item: self._send(*item), self._failed, name="aprebot-foxglove",
                                  maxsize=queue_ticks, threaded=threaded)
        get_logger("aprebot.view").info("foxglove_serving", url=self.url, channels=len(self._channels))

    @property
    def rig(self):
        """The sensor rig ``/tf_static`` is made of (None: not sent yet)."""
        return self._encoder.rig

    @rig.setter
    def rig(self, rig) -> None:
        self._encoder.rig = rig

    @property
    def url(self) -> str:
        """``ws://host:port`` of the server."""
        return f"ws://{self.host}:{self.port}"

    def _wanted(self) -> set[str]:
        return {topic for topic, ch in self._channels.items() if ch.has_sinks()}

    def on_mission_tick(self, tick) -> None:
        """Take tick ``tick``: when a client is subscribed, read what only this tick gives and
        hand it to the converter thread (dropped if that thread is behind)."""
        start = time.perf_counter()
        self.ticks += 1
        wanted = self._wanted()
        if wanted:
            if self._static_t is None or tick.t_s - self._static_t >= STATIC_EVERY_S or tick.t_s < self._static_t:
                self._encoder.resend_static()
                self._static_t = tick.t_s
            if not self._worker.put((tick_item(tick), wanted), block=False):
                self.dropped += 1
                if self.dropped == 1:
                    get_logger("aprebot.view").warning("foxglove_behind", url=self.url, queued=self._worker.maxsize,
                                                       action="ticks dropped from the live view (counted)")
        self.wall_s += time.perf_counter() - start

    def _failed(self, exc: Exception) -> None:  # a live view never stops the run: logged once
        if self._error is None:
            self._error = f"{type(exc).__name__}: {exc}"
            get_logger("aprebot.view").warning("foxglove_failed", url=self.url, error=self._error,
                                               action="this tick is not served")

    def _send(self, item, wanted) -> None:
        start = time.perf_counter()
        for topic, data, log_ns, _ in self._encoder.messages(*item, wanted=wanted):
            self._channels[topic].log(data, log_time=log_ns)
            self.messages += 1
        self.served += 1
        self.writer_s += time.perf_counter() - start

    def close(self) -> None:
        """Drain the queue and stop the server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._worker.close()
        for ch in self._channels.values():
            ch.close()
        self.server.stop()
        get_logger("aprebot.view").info("foxglove_stopped", url=self.url, ticks=self.ticks, served=self.served,
                                        dropped=self.dropped,
                                        loop_ms_per_tick=round(1e3 * self.wall_s / max(1, self.ticks), 3))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
