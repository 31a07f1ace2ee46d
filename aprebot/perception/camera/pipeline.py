"""``--perception lidar+camera``: LiDAR omnidirectional scanning with RGB-D active focusing
(Sec. IV-B, Alg. 1 and Alg. 2).

The LiDAR pathway (:class:`~aprebot.perception.lidar.pipeline.LidarPerception`) tracks everything around
the robot. Each RGB-D frame goes through :class:`CameraPipeline`: the detector (a YOLO-layout
ONNX model, :mod:`aprebot.perception.camera.detector`), ByteTrack on its boxes, depth BFS segmentation
seeded at each tracked box's centre, back-projection into the world with the robot's pose at the
frame's time, and a reference point, radius and velocity per camera track
(:mod:`aprebot.perception.camera.state`). :class:`~aprebot.perception.fusion.Fusion` binds
camera tracks to LiDAR tracks; a bound camera track is reported in the camera list under the
LiDAR id, so that while the camera has the target its state and T^C stand for the LiDAR's in the
tree (docs/design.md §2); that state is the two sensors' combined per axis of the camera's line of sight
(``fusion.per_axis``: the camera good across its ray, the LiDAR in range). The motion model
follows the track's class (:class:`~aprebot.perception.camera.state.TrackMotion`): ballistic for
a ball in the air, constant velocity for a stick's tip, smoothed differencing for a person.

A camera track with no LiDAR partner (not bound, not pairing, no LiDAR track within
``fusion.gate_m``: a thin stick the LiDAR misses, an object under its −7° edge close in front) is
reported once it has ``fusion.camera_only_min_s`` of 3-D measurements, under its own id
−(camera track id) (:func:`~aprebot.perception.fusion.camera_only_id`), which no LiDAR id can
take; the tree ranks it by its T^C (``fusion.camera_only: false`` leaves such tracks out, as the
LiDAR-covers-all design did). A person's vertical velocity is 0. A mask cut off by the left or right side of
the image gives no 3-D measurement (its centroid would be off towards the seen part).

Bad RGB-D frames (an image of the wrong shape or type, a depth image not matching it, a stale,
out-of-order or NaN-stamped frame) are counted, logged once per kind, and skipped. A camera
track is reported (extrapolated on its velocity) only while its newest 3-D measurement is at
most ``camera_state.hold_s`` old; it lives, keeping its binding, until ``max_gap_s``. NaN depths
are holes.
"""

from __future__ import annotations

import time

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.messages import Perception, TrackSet
from aprebot.perception.base import BadFrames, CameraBox, PerceptionModeError, PerceptionSource, register_mode
from aprebot.perception.camera.bytetrack import ByteTracker
from aprebot.perception.camera.state import Measurement, MotionFit, TrackMotion, measure, surface_offsets
from aprebot.perception.camera.depth_segment import Floor, segment_box
from aprebot.perception.fusion import (CameraObservation, Fusion, camera_only_id, camera_sigma, camera_state_covariance,
                                       fuse_per_axis, lidar_sigma, los_frame)
from aprebot.perception.lidar.pipeline import LidarPerception
from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig
from aprebot.core.transforms import Transform

__all__ = ["CameraTrack", "CameraPipeline", "LidarCameraPerception", "CAMERA_STAGES"]

#: Stage names, in order, of :attr:`CameraPipeline.last_timing_ms`.
CAMERA_STAGES = ("detect", "track", "segment", "state")


class CameraTrack:
    """One ByteTrack track lifted to 3-D: its latest measurement, motion model and class votes;
    ``cs`` is the ``camera_state`` section (its motion models' windows, and ``radius_gain``: the
    weight of a new measurement in its running radius); ``origin`` (3,) m, W: the camera's
    optical centre when it was last measured."""

    def __init__(self, track_id: int, cs, t_s: float):
        self.id = track_id
        self.radius_gain = float(cs.radius_gain)
        self.seen_s = float(t_s)  # time of the newest measurement (s), or of the track's start
        self.measured = 0  # 3-D measurements so far
        self.motion = TrackMotion(cs)
        self.last: Measurement | None = None
        self.r_m = 0.0
        self.votes: dict[str, float] = {}
        self.xyxy = np.zeros(4)
        self.origin = np.zeros(3)

    @property
    def label(self) -> str:
        return max(self.votes, key=self.votes.get) if self.votes else ""

    def add(self, m: Measurement, score: float, ground_z_m: float | None = None) -> None:
        """A new measurement with its detector score, over the floor at ``ground_z_m`` (m, W)."""
        self.votes[m.label] = self.votes.get(m.label, 0.0) + float(score)
        self.motion.add(m.t_s, m.p, m.label == "ball" and m.airborne, m.r, ground_z_m)
        g = self.radius_gain
        self.r_m = m.r if self.last is None else (1 - g) * self.r_m + g * m.r
        self.last = m
        self.seen_s = m.t_s
        self.measured += 1

    def fit(self) -> MotionFit:
        """The motion of the track's class at its newest measurement (:class:`TrackMotion`)."""
        return self.motion.fit(self.label)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and velocity (3,) m/s in W at ``t_s``, extrapolated from the newest
        measurement (under gravity for a ball in flight); a person's vertical velocity is 0."""
        p, v, _, _ = self.fit().at(t_s)
        return p, v


class CameraPipeline:
    """Alg. 2 on one RGB-D frame at a time (:meth:`process`)."""

    def __init__(self, config, rig: SensorRig, detector=None):
        if detector is None:
            from aprebot.perception.camera.detector import build_detector

            detector = build_detector(config)
        self.detector = detector
        self.rig = rig
        self.tracker = ByteTracker(config.camera_tracking, config.camera.rate_hz)
        self.cs = config.camera_state  # segmentation, 3-D measurement and motion models
        self.offsets = surface_offsets(self.cs)
        self.max_gap_s = self.cs.max_gap_s
        self.hold_s = self.cs.hold_s
        self.tracks: dict[int, CameraTrack] = {}
        self.last_timing_ms: dict[str, float] = {}
        self.last_detections = None
        self.last_boxes: list = []  # CameraBox per tracked box of the last frame (inspect())
        self.counts = {"detections": 0, "tracks": 0, "masks_empty": 0, "masks_fallback_seed": 0,
                       "masks_at_side": 0}

    def process(self, frame: RGBDFrame, world_from_camera: Transform, ground_z_m: float) -> list[CameraObservation]:
        """Detect, track, segment and measure; returns the tracks measured in this frame."""
        clock = time.perf_counter
        t0 = clock()
        det = self.detector.detect(frame.rgb)
        t1 = clock()
        boxes = self.tracker.update(det.xyxy, det.score, det.class_id)
        t2 = clock()
        masks = []
        k = frame.intrinsics
        floor = Floor(world_from_camera.R, world_from_camera.t, k,
                      ground_z_m + self.cs.ground_clear_m)
        for b in boxes:
            seg = segment_box(frame.depth_m, det.xyxy[b.det_index], self.cs, floor)
            masks.append(seg)
            if seg is None:
                self.counts["masks_empty"] += 1
            elif seg.fallback_seed:
                self.counts["masks_fallback_seed"] += 1
        t3 = clock()
        observations = []
        for b, seg in zip(boxes, masks):
            tr = self.tracks.get(b.id)
            if tr is None:
                tr = self.tracks[b.id] = CameraTrack(b.id, self.cs, frame.t_s)
                self.counts["tracks"] += 1
            tr.xyxy = np.asarray(det.xyxy[b.det_index], dtype=float)
            if seg is None:
                continue
            if seg.touches[0] or seg.touches[2]:  # cut off by a side of the image: its centre is not seen
                self.counts["masks_at_side"] += 1
                continue
            m = measure(seg, det.label[b.det_index], frame.t_s, frame.intrinsics, world_from_camera,
                        ground_z_m, self.cs, self.offsets)
            if m is None:
                continue
            tr.add(m, float(det.score[b.det_index]), ground_z_m)
            tr.origin = np.asarray(world_from_camera.t, dtype=float)
            observations.append(CameraObservation(tr.id, tr.xyxy, m.p, m.z_measured))
        t4 = clock()
        self.counts["detections"] += len(det)
        self.last_detections = det
        self.last_boxes = [CameraBox(b.id, det.xyxy[b.det_index], det.label[b.det_index], det.score[b.det_index],
                                     None if seg is None else seg.u, None if seg is None else seg.v)
                           for b, seg in zip(boxes, masks)]
        marks = (t0, t1, t2, t3, t4)
        self.last_timing_ms = {s: 1e3 * (marks[i + 1] - marks[i]) for i, s in enumerate(CAMERA_STAGES)}
        self.last_timing_ms["total"] = 1e3 * (t4 - t0)
        self.last_timing_ms["detections"] = float(len(det))
        return observations

    def expire(self, t_s: float) -> list[int]:
        """Drop the tracks without a measurement for ``max_gap_s`` at ``t_s``; their ids."""
        gone = [i for i, tr in self.tracks.items() if t_s - tr.seen_s > self.max_gap_s]
        for i in gone:
            del self.tracks[i]
        return gone


class LidarCameraPerception(PerceptionSource):
    """LiDAR tracks for the whole scene, the camera's refined state for the tracks it is bound to."""

    name = "lidar+camera"
    needs_lidar = True
    needs_camera = True

    def __init__(self, config, rig: SensorRig, detector=None):
        self.lidar = LidarPerception(config, rig)
        self.camera = CameraPipeline(config, rig, detector)
        self.fusion = Fusion(config.fusion, config.camera.rate_hz)
        self.rig = rig
        self.max_frame_age_s = config.lidar_tracking.max_frame_age_s
        self.base_height_m = config.lidar_tracking.base_height_m
        self._bad = BadFrames(get_logger("aprebot.perception.camera.pipeline"), "camera_frame_skipped",
                              "camera tracks coast on it")
        self._last_frame_t: float | None = None
        self._counts = {"camera_frames_used": 0, "camera_bound_ticks": 0, "camera_only_ticks": 0}

    def check(self, frame: RGBDFrame, now_s: float) -> str:
        """Why ``frame`` cannot be used ('' when it can)."""
        rgb, depth = frame.rgb, frame.depth_m
        if not np.isfinite(frame.t_s):
            return "non-finite frame stamp"
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            return f"rgb image {getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}, expected (H, W, 3) uint8"
        if not isinstance(depth, np.ndarray) or depth.shape != rgb.shape[:2]:
            return f"depth image {getattr(depth, 'shape', type(depth).__name__)} does not match rgb {rgb.shape[:2]}"
        if now_s - frame.t_s > self.max_frame_age_s:
            return f"stale frame: {now_s - frame.t_s:.3f} s old (limit {self.max_frame_age_s} s)"
        if self._last_frame_t is not None and frame.t_s <= self._last_frame_t:
            return f"out-of-order frame stamped {frame.t_s:.3f} s after {self._last_frame_t:.3f} s"
        return ""

    def update(self, t_s: float, odometry: Odometry, lidar: LidarFrame | None,
               rgbd: RGBDFrame | None) -> Perception:
        out = self.lidar.update(t_s, odometry, lidar, None)
        self._camera_new = False
        if rgbd is not None:
            problem = self.check(rgbd, t_s)
            if problem:
                self._bad.note(problem, t_s)
            else:
                self._frame(rgbd, t_s, out.lidar)
                self._camera_new = True
        for cid in self.camera.expire(t_s):
            self.fusion.forget(cid)
        camera = self._camera_tracks(t_s, out.lidar)
        if len(camera):
            only = camera.ids < 0
            self._counts["camera_bound_ticks"] += int(not only.all())
            self._counts["camera_only_ticks"] += int(only.any())
        return Perception(t_s, out.robot, out.lidar, camera, out.static_xy)

    def _frame(self, frame: RGBDFrame, t_s: float, lidar_now: TrackSet) -> None:
        self._last_frame_t = frame.t_s
        pipe = self.lidar.pipeline
        R, p = pipe.poses.at(np.array([frame.t_s]))
        world_from_camera = Transform(R[0], p[0]).compose(self.rig.body_from_camera)
        ground = pipe.ground_z_m if pipe.ground_z_m is not None else float(p[0][2]) - self.base_height_m
        observations = self.camera.process(frame, world_from_camera, ground)
        lidar_then = lidar_now if abs(frame.t_s - t_s) < 1e-9 else pipe.tracker.tracks(frame.t_s)
        camera_from_world = world_from_camera.inverse()
        intr = frame.intrinsics

        def project(points_w):
            pc = camera_from_world.apply(points_w)
            return intr.project(pc), pc[:, 2] > 0

        self.fusion.update(observations, lidar_then, project)
        self._counts["camera_frames_used"] += 1

    def _camera_tracks(self, t_s: float, lidar: TrackSet) -> TrackSet:
        """The camera tracks measured within ``camera_state.hold_s`` of ``t_s``, extrapolated to
        ``t_s``: the bound ones under their LiDAR ids (their state combined with the LiDAR
        track's, :meth:`_fused`), then those with no LiDAR partner under :func:`camera_only_id`
        (when ``fusion.camera_only``)."""
        ids, ps, vs, rs, labels = [], [], [], [], []
        hold = self.camera.hold_s
        fs = self.fusion.fs

        def add(track_id, tr, row=None):
            p, v = tr.state(t_s) if row is None or not fs.per_axis else self._fused(t_s, tr, lidar, row)
            ids.append(track_id)
            ps.append(p)
            vs.append(v)
            rs.append(tr.r_m)
            labels.append(tr.label)

        bound = self.fusion.bound
        for cid, lid in sorted(bound.items(), key=lambda kv: kv[1]):
            tr = self.camera.tracks.get(cid)
            if tr is None or tr.last is None or lid in ids or t_s - tr.last.t_s > hold:
                continue
            add(lid, tr, lidar.index_of(lid))
        if fs.camera_only:
            for cid in sorted(self.camera.tracks):
                tr = self.camera.tracks[cid]
                if (cid in bound or tr.last is None or tr.measured < self.fusion.camera_only_min_frames
                        or t_s - tr.last.t_s > hold):
                    continue
                p, _ = tr.state(t_s)
                if not self.fusion.has_partner(cid, p, tr.last.z_measured, lidar):
                    add(camera_only_id(cid), tr)
        if not ids:
            return TrackSet.empty()
        return TrackSet.from_arrays(ids, ps, vs, rs, labels)

    def _fused(self, t_s: float, tr: CameraTrack, lidar: TrackSet, row: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and velocity (3,) m/s in W at ``t_s`` of a camera track and the LiDAR
        track in ``row`` of ``lidar``, combined per axis of the camera's line of sight by inverse
        variance (:func:`~aprebot.perception.fusion.fuse_per_axis`): the camera's variances from its
        fit and ``fusion``'s camera σ, the LiDAR's from ``fusion``'s LiDAR σ. A stick keeps the
        camera's position (its tip; the LiDAR's is the shaft's centre), a height the camera did
        not measure is the LiDAR's, a person's vertical velocity is 0."""
        fs = self.fusion.fs
        fit = tr.fit()
        p_c, v_c, _, _ = fit.at(t_s)
        ray = p_c - tr.origin
        d = float(np.linalg.norm(ray))
        R = los_frame(ray)
        var_p, var_v = camera_state_covariance(fit, t_s, camera_sigma(fs, d), fs.unknown_velocity_m_s)
        if not tr.last.z_measured:
            var_p[2] = np.inf
        lp = lidar_sigma(fs, d) ** 2
        lv = np.full(3, fs.lidar_velocity_m_s ** 2)
        label = tr.label
        p = p_c if label == "stick" else fuse_per_axis(p_c, var_p, lidar.p[row], lp, R)[0]
        v = fuse_per_axis(v_c, var_v, lidar.v[row], lv, R)[0]
        if label == "human":
            v[2] = 0.0
        return p, v

    def inspect(self) -> dict:
        out = self.lidar.inspect()
        if getattr(self, "_camera_new", False):
            out["camera"] = self.camera.last_boxes
        return out

    def stats(self) -> dict:
        cam = {f"camera_{k}": v for k, v in self.camera.counts.items()}
        fus = {f"fusion_{k}": v for k, v in self.fusion.counts.items()}
        c = self._counts
        return {**self.lidar.stats(), "camera_frames_used": c["camera_frames_used"], "camera_frames_bad": self._bad.count,
                "camera_bound_ticks": c["camera_bound_ticks"], "camera_only_ticks": c["camera_only_ticks"], **cam, **fus,
                "camera_boxes_bad": self.camera.tracker.counts.get("boxes_bad", 0)}


@register_mode("lidar+camera", "LiDAR scanning (Alg. 1) + RGB-D active focusing (Alg. 2): detector, ByteTrack, "
               "depth BFS; the camera's and the LiDAR's states combined per axis for the target it sees")
def _lidar_camera(config, rig: SensorRig, oracle):
    from aprebot.perception.camera.detector import DetectorError

    try:
        return LidarCameraPerception(config, rig)
    except DetectorError as exc:
        raise PerceptionModeError(f"perception mode 'lidar+camera': {exc}") from None
