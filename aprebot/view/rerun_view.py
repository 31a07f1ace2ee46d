"""The live view: a run streamed to the rerun viewer, or saved as an ``.rrd`` file it opens.

:class:`RerunView` is a :class:`~aprebot.robot.mission.MissionTap` (``aprebot run --view``):
each tick it logs, on the ``robot_time`` timeline (s of robot clock; also ``tick``), what the
robot saw and decided —

- ``world/lidar/cloud``: the LiDAR frame of the tick (only on a new frame), in W through the
  odometry pose ∘ ``rig.body_from_lidar``, coloured by height;
- ``world/lidar/clusters``: the frame's clusters as boxes (on the ticks that clustered one);
- ``world/tracks``: one sphere per track id (radius r) coloured by threat (green → red, grey:
  unknown), labelled ``#id T=…``, with ``world/tracks/velocity`` arrows (m/s → m over 0.5 s);
- ``world/target``: a ring round the engaged target as measured at the tick, labelled
  ``target measured (camera|lidar)`` with its distance, and ``world/target_forecast``: a ring round
  the forecast the tree acts on (``forecast +0.37 s``: ``prediction.latency_s`` ahead, stopped at
  the closest approach) with a line from the measured one (both cleared when there is no target;
  a recording without the measured state has one ring, ``target (lidar)``);
- ``world/robot``: the base pose (Transform3D) with the body box and the safety radius under
  it; ``world/path``: the path so far;
- ``world/camera``: the camera's pose and Pinhole (the rig's intrinsics), its ``image``, the
  tracked ``image/boxes`` (label, ByteTrack id, score) and ``image/mask`` (SegmentationImage of
  the depth masks, pixel = track id) — only on ticks with a new RGB-D frame;
- ``plots/threat_lidar`` (T^L), ``plots/threat`` (T, T^C when the camera has the target),
  ``plots/beta`` (β), ``plots/target_distance_m`` (to the measured target) and
  ``plots/target_forecast_distance_m`` (to its forecast); ``log/behaviour`` (TextLog on a change of
  behaviour or target, and each skill started); ``log/reflex_plan`` (TextLog of each choice of the
  planned reflex: the motion, its predicted clearance and the best candidates'); ``tree`` (TextDocument of the tree's status, on
  a change).

Everything is drawn from the tick's record (:attr:`aprebot.robot.tick.MissionTick.record`), so
:func:`recording_to_rrd` draws a recording (``aprebot view FILE.mcap --rrd OUT.rrd``) exactly as
the live run was drawn. rerun is imported on first use: without the ``view`` extra the view
raises :class:`ViewError`, one line naming the pip command.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from aprebot.core.transforms import Transform, yaw_to_quat
from aprebot.record.tick import tree_text
from aprebot.view import behaviour_rgb, height_rgb, merged_tracks, target_layers, threat_of, threat_rgb, tick_target

__all__ = ["RerunView", "RerunLogger", "ViewError", "import_rerun", "lidar_in_world", "world_from_body_of",
           "recording_to_rrd", "robot_radius_of", "TickFrames", "open_stream", "GO2_HALF_SIZE_M", "TIMELINE"]

#: Half extents (m) of the Go2's body box drawn at the base (x forward, y left, z up).
GO2_HALF_SIZE_M = (0.35, 0.155, 0.10)
#: The timeline every tick is logged on (a duration, s of robot clock).
TIMELINE = "robot_time"
#: Velocity arrows show where a track is this many seconds ahead (m/s → m).
ARROW_S = 0.5
#: The path is re-logged every this many ticks (a growing strip costs O(n) to log).
PATH_EVERY = 5


class ViewError(RuntimeError):
    """The view cannot run (rerun-sdk missing, the viewer cannot start, the file cannot be
    written); the message is one line naming the problem."""


def import_rerun():
    """The ``rerun`` module, or :class:`ViewError` naming the extra to install."""
    try:
        import rerun as rr
    except ImportError as exc:
        raise ViewError(f"the live view needs rerun-sdk ({exc}): pip install 'aprebot[view]'") from None
    return rr


def world_from_body_of(record: dict, odom=None) -> Transform | None:
    """W ← B at the tick: from the odometry (full orientation) when given, else from the record's
    ``robot`` position and yaw (level body); None when the tick has neither."""
    if odom is not None:
        return odom.world_from_body
    robot = record.get("robot")
    if not robot:
        return None
    return Transform.from_pose(robot["p"], yaw_to_quat(robot["yaw"]))


def lidar_in_world(lidar, world_from_body: Transform, rig) -> np.ndarray:
    """A LiDAR frame's points (N, 3) m in W: ``world_from_body`` ∘ ``rig.body_from_lidar``
    (not deskewed: the view shows the frame as measured at the tick's pose); non-finite dropped."""
    pts = np.asarray(lidar.points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    return world_from_body.compose(rig.body_from_lidar).apply(pts)


def _ring(center, radius_m: float, n: int = 40) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    c = np.asarray(center, dtype=float)
    return np.stack([c[0] + radius_m * np.cos(a), c[1] + radius_m * np.sin(a), np.full(n + 1, c[2])], axis=1)


class RerunLogger:
    """Logs tick records into one rerun recording stream ``stream`` (``rr`` the rerun module),
    keeping what it needs across ticks: the robot's path, the last behaviour and tree text (logged
    only on a change). ``rig`` (:class:`~aprebot.core.frames.SensorRig`) places the camera; without
    it the camera entities are left out. ``robot_radius_m`` draws the safety radius."""

    def __init__(self, rr, stream, rig=None, *, robot_radius_m: float):
        self.rr, self.stream, self.rig = rr, stream, rig
        self.path: list[list[float]] = []
        self.ticks = 0
        self._behaviour: tuple | None = None
        self._tree = None
        self._had_target = False
        self._series: set[str] = set()  # distance series whose name is logged (known at the first target)
        self._log_static(robot_radius_m)

    def _log(self, entity: str, *archetypes, static: bool = False) -> None:
        self.stream.log(entity, *archetypes, static=static)

    def _log_static(self, robot_radius_m: float) -> None:
        rr = self.rr
        self._log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        h = GO2_HALF_SIZE_M
        self._log("world/robot/body", rr.Boxes3D(centers=[[0.0, 0.0, 0.0]], half_sizes=[h], colors=[(90, 90, 200)]),
                  static=True)
        self._log("world/robot/heading", rr.Arrows3D(origins=[[0.0, 0.0, 0.0]], vectors=[[0.6, 0.0, 0.0]],
                                                     colors=[(90, 90, 200)]), static=True)
        self._log("world/robot/safety", rr.LineStrips3D([_ring((0.0, 0.0, -h[2]), robot_radius_m)],
                                                        colors=[(90, 90, 200)], radii=[0.005]), static=True)
        for name, label, rgb in (("threat_lidar", "T^L (LiDAR max)", (214, 39, 40)),
                                 ("threat", "T (target; T^C with the camera)", (255, 127, 14)),
                                 ("beta", "β", (31, 119, 180))):
            self._log(f"plots/{name}", rr.SeriesLines(colors=[rgb], names=[label], widths=[2.0]), static=True)
        if self.rig is not None:
            k = self.rig.intrinsics
            self._log("world/camera", rr.Pinhole(image_from_camera=k.K, resolution=[k.width, k.height],
                                                 camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.5),
                      static=True)

    def log(self, record: dict, *, k: int | None = None, cloud_w: np.ndarray | None = None,
            rgb: np.ndarray | None = None, mask: np.ndarray | None = None,
            world_from_body: Transform | None = None) -> None:
        """Log one tick: ``record`` (the tick's JSON object), tick index ``k`` (default: a count),
        the new LiDAR frame in W ``cloud_w`` (N, 3) m, the new colour image ``rgb`` (H, W, 3)
        uint8 with its label image ``mask`` (H, W), the pose ``world_from_body`` (default: from
        the record's robot position and yaw)."""
        s = self.stream
        s.set_time("tick", sequence=int(self.ticks if k is None else k))
        s.set_time(TIMELINE, duration=float(record["t"]))
        self.ticks += 1
        pose = world_from_body if world_from_body is not None else world_from_body_of(record)
        self._log_world(record, cloud_w)
        if pose is not None:
            self._log_robot(record, pose)
        if rgb is not None:
            self._log_camera(record, rgb, mask, pose)
        self._log_scalars_and_text(record)

    def _log_world(self, record: dict, cloud_w) -> None:
        rr = self.rr
        if cloud_w is not None:
            pts = np.asarray(cloud_w, dtype=np.float32).reshape(-1, 3)
            self._log("world/lidar/cloud", rr.Points3D(pts, colors=height_rgb(pts[:, 2]), radii=[0.015]))
        cl = record.get("clusters")
        if cl is not None:
            lo, hi = np.asarray(cl["min"], dtype=float).reshape(-1, 3), np.asarray(cl["max"], dtype=float).reshape(-1, 3)
            self._log("world/lidar/clusters", rr.Boxes3D(centers=0.5 * (lo + hi), half_sizes=np.maximum(0.5 * (hi - lo), 0.01),
                                                         colors=[(200, 200, 200)] * len(lo),
                                                         labels=[f"{n} pts" for n in cl["n_points"]]))
        tracks = merged_tracks(record)
        if tracks:
            p = np.array([t["p"] for t in tracks], dtype=float)
            v = np.array([t["v"] for t in tracks], dtype=float)
            colours = [threat_rgb(t["threat"]) for t in tracks]
            labels = [f"#{t['id']}" + ("" if t["threat"] is None else f" T={t['threat']:.2f}")
                      + (f" {t['label']}" if t.get("label") else "") for t in tracks]
            self._log("world/tracks", rr.Points3D(p, radii=[max(float(t["r"]), 0.05) for t in tracks], colors=colours,
                                                  labels=labels, show_labels=True))
            self._log("world/tracks/velocity", rr.Arrows3D(origins=p, vectors=ARROW_S * v, colors=colours))
        else:
            self._log("world/tracks", rr.Clear(recursive=True))
        tgt = record.get("target")
        layers = target_layers(tgt)
        if layers:
            for item in layers:
                forecast = item["kind"] == "forecast"
                ring = _ring(item["p"], (1.15 if forecast else 1.3) * max(float(item["r"]), 0.05))
                strips = [ring, np.array([layers[0]["p"], item["p"]], dtype=float)] if forecast else [ring]
                d = "" if item["distance_m"] is None else f" {item['distance_m']:.2f} m"
                self._log("world/target_forecast" if forecast else "world/target",
                          rr.LineStrips3D(strips, colors=[item["rgb"]] * len(strips), radii=[0.012 if forecast else 0.02],
                                          labels=[f"#{tgt['id']} {item['label']}{d}"] + [""] * (len(strips) - 1),
                                          show_labels=True))
            if len(layers) == 1 and self._had_target:
                self._log("world/target_forecast", rr.Clear(recursive=False))
            self._had_target = True
        elif self._had_target:
            self._log("world/target", rr.Clear(recursive=False))
            self._log("world/target_forecast", rr.Clear(recursive=False))
            self._had_target = False

    def _log_robot(self, record: dict, pose: Transform) -> None:
        rr = self.rr
        self._log("world/robot", rr.Transform3D(translation=pose.t, mat3x3=pose.R))
        self.path.append([float(x) for x in pose.t])
        if len(self.path) >= 2 and (len(self.path) % PATH_EVERY == 1 or len(self.path) == 2):
            d = record.get("decision") or {}
            self._log("world/path", rr.LineStrips3D([self.path], colors=[behaviour_rgb(d.get("behaviour", ""))],
                                                    radii=[0.01]))

    def _log_camera(self, record: dict, rgb, mask, pose: Transform | None) -> None:
        rr = self.rr
        if self.rig is None:
            return
        if pose is not None:
            cam = pose.compose(self.rig.body_from_camera)
            self._log("world/camera", rr.Transform3D(translation=cam.t, mat3x3=cam.R))
        self._log("world/camera/image", rr.Image(np.ascontiguousarray(rgb, dtype=np.uint8)))
        boxes = record.get("camera") or []
        if boxes:
            xyxy = np.array([b["xyxy"] for b in boxes], dtype=float)
            self._log("world/camera/image/boxes", rr.Boxes2D(
                array=xyxy, array_format=rr.Box2DFormat.XYXY, class_ids=[int(b["track_id"]) for b in boxes],
                labels=[f"{b['label']} #{b['track_id']} {b['score']:.2f}" for b in boxes], show_labels=True))
        else:
            self._log("world/camera/image/boxes", rr.Clear(recursive=False))
        if mask is not None:
            self._log("world/camera/image/mask", rr.SegmentationImage(np.asarray(mask, dtype=np.uint16), opacity=0.5))

    def _log_scalars_and_text(self, record: dict) -> None:
        rr = self.rr
        tl, th, beta = threat_of(record)
        for name, value in (("threat_lidar", tl), ("threat", th), ("beta", beta)):
            self._log(f"plots/{name}", rr.Scalars(value))
        for item in target_layers(record.get("target")):
            forecast = item["kind"] == "forecast"
            name = "target_forecast_distance_m" if forecast else "target_distance_m"
            if name not in self._series:  # the series' name says what it measures: known at the first target
                label = (f"distance to {item['label']} (m)" if forecast else
                         "distance to target, measured (m)" if item["kind"] == "measured" else "distance to target (m)")
                rgb = (0, 150, 200) if forecast else (44, 160, 44)
                self._log(f"plots/{name}", rr.SeriesLines(colors=[rgb], names=[label], widths=[2.0]), static=True)
                self._series.add(name)
            if item["distance_m"] is not None:
                self._log(f"plots/{name}", rr.Scalars(float(item["distance_m"])))
        d = record.get("decision") or {}
        now = (d.get("behaviour"), d.get("target_id"))
        if now != self._behaviour:
            tid = "none" if now[1] is None else f"#{now[1]}"
            self._log("log/behaviour", rr.TextLog(f"{now[0]} (target {tid}, T={th:.2f}, β={beta:.2f})",
                                                  level="INFO", color=behaviour_rgb(now[0] or "")))
            self._behaviour = now
        if record.get("skill"):
            self._log("log/behaviour", rr.TextLog(f"skill {record['skill']} started", level="WARN"))
        plan = d.get("reflex_plan")
        if plan and plan.get("mode") in ("commit", "walk"):  # the planner's choice, with its clearances
            cands = ", ".join(f"{n} {c:+.2f}" for n, c in (plan.get("candidates") or {}).items())
            self._log("log/reflex_plan", rr.TextLog(f"{plan['mode']} {plan.get('choice')} (clears "
                                                    f"{plan.get('clear_m', 0.0):+.2f} m; carry on "
                                                    f"{plan.get('carry_on_m', 0.0):+.2f} m; best: {cands})",
                                                    level="WARN"))
        text = tree_text(record.get("tree"))
        if text and text != self._tree:
            self._log("tree", rr.TextDocument(f"```\n{text}\n```", media_type=rr.MediaType.MARKDOWN))
            self._tree = text


def _blueprint(rr):
    """Three panes: the 3-D world, the camera image with its boxes and masks, and the time
    series with the behaviour log and the tree."""
    bp = rr.blueprint
    return bp.Blueprint(bp.Horizontal(
        bp.Spatial3DView(origin="world", name="world (W)"),
        bp.Vertical(bp.Spatial2DView(origin="world/camera", name="camera"),
                    bp.TimeSeriesView(origin="plots", name="T^L, T, β"),
                    bp.Horizontal(bp.TextLogView(origin="log", name="behaviour"),
                                  bp.TextDocumentView(origin="tree", name="tree"))),
        column_shares=[3, 2]), collapse_panels=True)


def open_stream(path: str | Path | None = None, *, spawn: bool = True, application_id: str = "aprebot"):
    """``(rr, stream)``: a new rerun recording stream saving to ``path`` (an ``.rrd``; parent
    folders made) or, without a path, streaming to a spawned viewer (``spawn``); ViewError when
    neither is asked for or the sink cannot be opened."""
    rr = import_rerun()
    stream = rr.RecordingStream(application_id)
    blueprint = _blueprint(rr)
    try:
        if path is not None:
            path = Path(path)
            path.parent.mkdir(parents=True, exist_ok=True)
            stream.save(path, default_blueprint=blueprint)
        elif spawn:
            stream.spawn(default_blueprint=blueprint)
        else:
            raise ViewError("the view needs an .rrd path or spawn=True")
    except ViewError:
        raise
    except Exception as exc:  # noqa: BLE001 — rerun's own errors become one line
        where = f"{path}" if path is not None else "the rerun viewer"
        raise ViewError(f"{where}: cannot open the view ({type(exc).__name__}: {exc})") from None
    return rr, stream


class RerunView:
    """The live view as a mission tap: ``RerunView(config, rig, path="run.rrd")`` saves an
    ``.rrd``; without a path it spawns the rerun viewer (``spawn``). A context manager: leaving
    it flushes and closes the stream (the file is complete). ``config`` gives the robot's safety
    radius; ``rig`` places the LiDAR and the camera on the body."""

    def __init__(self, config, rig, *, spawn: bool = True, path: str | Path | None = None):
        self.path = None if path is None else Path(path)
        rr, self.stream = open_stream(self.path, spawn=spawn)
        radius = float(config.robot.radius_m)
        self.logger = RerunLogger(rr, self.stream, rig, robot_radius_m=radius)
        self.rig = rig
        self._closed = False

    def on_mission_tick(self, tick) -> None:
        """Log the tick (the cloud only on a new LiDAR frame, the image only on a new RGB-D one)."""
        record = tick.record
        target = tick_target(tick, record)
        if target is not record.get("target"):  # the measured state from the tick (the record is shared: a copy)
            record = {**record, "target": target}
        pose = world_from_body_of(record, tick.odom)
        cloud = None
        if tick.lidar is not None and pose is not None and len(tick.lidar):
            cloud = lidar_in_world(tick.lidar, pose, self.rig)
        rgb = mask = None
        if tick.rgbd is not None:
            rgb = tick.rgbd.rgb
            mask = tick.masks
        self.logger.log(record, k=tick.k, cloud_w=cloud, rgb=rgb, mask=mask, world_from_body=pose)

    def close(self) -> None:
        """Flush and close the stream (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.stream.flush()
        self.stream.disconnect()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def recording_to_rrd(recording, path: str | Path, *, progress=None) -> dict:
    """Draw a recording (:func:`aprebot.record.reader.open_recording`'s ``Recording``) into the
    ``.rrd`` file ``path``, tick by tick as the live view would have: each tick's LiDAR frame,
    RGB-D frame and masks are the messages logged at its time. Returns counts: ``ticks``,
    ``clouds``, ``images``, and ``skipped`` messages whose tick is not in the recording."""
    rr, stream = open_stream(path, spawn=False)
    rig = recording.rig
    logger = RerunLogger(rr, stream, rig, robot_radius_m=robot_radius_of(recording.meta))
    counts = {"ticks": 0, "clouds": 0, "images": 0, "skipped": 0}
    frames = TickFrames(recording)
    try:
        for k, (record, got) in enumerate(frames):
            pose = world_from_body_of(record, got.get("odom"))
            cloud = None
            if "lidar" in got and pose is not None and rig is not None:
                cloud = lidar_in_world(got["lidar"], pose, rig)
                counts["clouds"] += 1
            rgb = got["rgbd"].rgb if "rgbd" in got else None
            counts["images"] += rgb is not None
            logger.log(record, k=k, cloud_w=cloud, rgb=rgb, mask=got.get("masks") if rgb is not None else None,
                       world_from_body=pose)
            counts["ticks"] += 1
            if progress:
                progress(k)
    finally:
        stream.flush()
        stream.disconnect()
    counts["skipped"] = frames.skipped
    return counts


def robot_radius_of(meta: dict | None) -> float:
    """The robot's safety radius (m) from a recording's metadata (its config YAML), else the
    declared default of ``robot.radius_m``."""
    try:  # the project's bounded loader: a received recording's config is not trusted
        from aprebot.config.yamlpos import load_yaml_text

        cfg = load_yaml_text((meta or {}).get("config_yaml", ""), "recording config").data or {}
        return float(cfg.get("robot", {}).get("radius_m", _declared_radius_m()))
    except Exception:  # noqa: BLE001 — a picture never fails on metadata
        return _declared_radius_m()


def _declared_radius_m() -> float:
    from aprebot.config.schema import SCHEMA, discover

    discover()
    return float(SCHEMA["robot"].params["radius_m"].default)


class TickFrames:
    """Iterating yields ``(tick record, {role: value})`` for every tick of ``recording`` in
    order, with the decoded sensor messages (roles ``lidar``, ``rgbd``, ``masks``, ``odom`` by
    default) whose log time is the tick's (the writer logs a frame at the tick that consumed
    it). Messages are read in one pass in file (log-time) order, never all held at once; one
    whose tick is not in the recording is counted in ``skipped`` and dropped."""

    def __init__(self, recording, roles: tuple[str, ...] = ("lidar", "rgbd", "masks", "odom")):
        self.recording = recording
        self.roles = tuple(roles)
        self.skipped = 0

    def __iter__(self):
        messages = iter(self.recording.messages(set(self.roles)))
        pending = next(messages, None)
        for record in self.recording.ticks():
            t_ns = int(round(float(record["t"]) * 1e9))
            got: dict = {}
            while pending is not None:
                if pending.log_time_ns > t_ns:
                    break
                if pending.log_time_ns == t_ns:
                    got[pending.role] = pending.value
                else:
                    self.skipped += 1
                pending = next(messages, None)
            yield record, got
        if pending is not None:
            self.skipped += 1 + sum(1 for _ in messages)
