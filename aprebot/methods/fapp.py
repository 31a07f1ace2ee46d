"""FAPP baseline (Lu et al., "FAPP: Fast and Adaptive Perception and Planning for UAVs in Dynamic
Cluttered Environments", T-RO): explicit LiDAR clustering and constant-velocity Kalman tracking,
a fixed time-to-collision trigger and an evasive velocity away from the predicted collision. It
is Table I's "LiDAR clustering and tracking" row: LiDAR only, no camera, no reorientation.

Perception, once per new LiDAR frame, on the cleaned cloud of :class:`~aprebot.methods.base.LidarBaseline`
(ground and self box removed; the points of the last ``lidar_tracking.accumulate_s``, the 10 Hz
MID-360 frame FAPP used), with FAPP's published parameters (config section ``fapp``):

1. Region of interest: a ``roi_xy_m`` square (8 × 8 m) around the robot in its body frame, as a
   sensor-frame crop is, and ``roi_height_m`` (2.2 m) above the ground (odometry base height
   minus ``lidar_tracking.base_height_m``).
2. ``voxel_m`` (5 cm) voxels, then DBSCAN (``dbscan_eps_m``, ``dbscan_min_samples``: see the
   settings for why 0.25 m and 3 points suit a 10k-point MID-360 frame). Each cluster is its
   centroid (the mean of its points, W) and a radius: the largest horizontal distance from the
   centroid to a point (at least half a voxel). Clusters wider than ``max_cluster_size_m`` are
   structure and dropped.
3. Greedy nearest-neighbour association: all (track prediction, centroid) pairs within the
   ``gate_m`` (0.8 m) 3-D gate, nearest first, each track and cluster used once. A matched track
   gets a Kalman update, an unmatched cluster a new track, and a track is deleted
   ``delete_after_frames`` (20) frames after its last update (frames that never arrive count
   by time, at ``lidar.rate_hz``, so a silent LiDAR cannot leave ghosts coasting forever).

The Kalman filter (:class:`ConstantVelocityKF`) has the state [p, v] (6,) in W, transition
p ← p + v·dt, and Q = ``process_noise``·I per LiDAR frame period, scaled by the elapsed time over
that period (FAPP's 0.1·I at the frame rate; twice that across a skipped frame). Its measurement is
[p, v]: the cluster centroid and, as velocity, the centroid's finite difference between the
track's last two detections, with R = diag(0.09·I, 0.4·I) — FAPP's R gives a velocity variance,
so it measures a velocity; a track's first detection has no difference yet and sets its state
(at rest, velocity σ ``init_vel_sigma_m_s``). filterpy is not imported: the runtime must not pull
matplotlib (tests/test_fapp.py checks this filter against filterpy's).

Reaction, every control tick: each track with ``min_updates`` detections and a horizontal speed
over ``dynamic_speed_m_s`` is predicted to the tick under constant velocity, and its planar
closest approach to the robot computed: the time t_ca at which it passes nearest and the miss
distance then. The robot is taken where it stands (its own velocity is left out: it is zero
except while it evades, and counting the sidestep would end the threat the moment the robot
starts moving, so it would chatter). The trigger is a fixed rule on the time to contact: with
reach = ``robot.radius_m`` + the track's radius + ``trigger_margin_m``, the track is on a collision
course when t_ca > 0 and miss < reach, and triggers when the time it first comes within reach,
t_contact = t_ca − √(reach² − miss²)/speed, is ≤ ``trigger_ttc_s`` (the closest approach of a slow
walker comes ~1 s after contact: a trigger on t_ca would fire at contact). While
it holds, and ``hold_s`` after, the robot steps at ``max_speed_m_s`` perpendicular to the
obstacle's velocity, to the side of its path it is already on (head-on, under
``head_on_miss_m``: its own left); the side is chosen once per engagement, so velocity jitter
cannot flip it, and an engagement that takes over from one still running keeps its direction (a
person's points often split into several clusters, bands of the scan pattern, each a track: a
second track of the same person must not send the robot back across the path). The yaw rate is
0. The logged threat of a track on a collision course is ttc/(ttc + t_contact) in (0, 1]: it grows
as t_contact shrinks and passes 0.5 at the trigger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame
from aprebot.core.messages import Perception, TrackSet
from aprebot.core.transforms import world_to_body
from aprebot.methods import register_method
from aprebot.methods.base import Action, Cloud, LidarBaseline
from aprebot.perception.lidar.frontend import dbscan, voxel_downsample

__all__ = ["ConstantVelocityKF", "FappTracker", "Fapp", "detect_clusters", "closest_approach"]


# -- Kalman filter ----------------------------------------------------------------------------


class ConstantVelocityKF:
    """A textbook constant-velocity Kalman filter on the state x = [p, v] (6,) in W (m, m/s) with
    covariance ``P`` (6, 6). :meth:`predict` and :meth:`update` are filterpy's
    ``KalmanFilter.predict``/``update`` (Joseph-form covariance update) written out in numpy."""

    def __init__(self, p0_m: np.ndarray, pos_var_m2: float, vel_var_m2_s2: float):
        self.x = np.concatenate([np.asarray(p0_m, dtype=float).reshape(3), np.zeros(3)])
        self.P = np.diag([pos_var_m2] * 3 + [vel_var_m2_s2] * 3).astype(float)

    @staticmethod
    def transition(dt_s: float) -> np.ndarray:
        """F (6, 6): p ← p + v·dt, v ← v."""
        F = np.eye(6)
        F[0, 3] = F[1, 4] = F[2, 5] = dt_s
        return F

    def predict(self, dt_s: float, q: float) -> None:
        """Advance ``dt_s`` seconds with process noise Q = ``q``·I (6, 6)."""
        F = self.transition(dt_s)
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + q * np.eye(6)

    def update(self, z: np.ndarray, R: np.ndarray, H: np.ndarray) -> None:
        """Fuse measurement ``z`` (k,) = H x + noise of covariance ``R`` (k, k)."""
        z = np.asarray(z, dtype=float)
        y = z - H @ self.x
        PHt = self.P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T  # P Hᵀ S⁻¹ (S symmetric)
        self.x = self.x + K @ y
        I_KH = np.eye(6) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T

    def mean_at(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m and velocity (3,) m/s extrapolated ``dt_s`` seconds ahead (no update)."""
        return self.x[:3] + self.x[3:] * dt_s, self.x[3:].copy()


# -- detection --------------------------------------------------------------------------------


def detect_clusters(points_w: np.ndarray, points_b: np.ndarray, ground_z_m: float,
                    p) -> tuple[np.ndarray, np.ndarray]:
    """FAPP's front end on one cleaned cloud, ``p`` the ``fapp`` settings (``config.fapp``): ROI
    crop (square of edge ``roi_xy_m`` around the robot in B, up to ``roi_height_m`` above
    ``ground_z_m`` in W), ``voxel_m`` voxels, DBSCAN.
    Returns the clusters' centroids (n, 3) m in W and radii (n,) m (largest horizontal distance
    of a point from its centroid, at least half a voxel); clusters wider than
    ``max_cluster_size_m`` are dropped."""
    pw = np.asarray(points_w, dtype=float)
    pb = np.asarray(points_b, dtype=float)
    empty = (np.zeros((0, 3)), np.zeros(0))
    if pw.shape[0] == 0:
        return empty
    half = 0.5 * p.roi_xy_m
    keep = (np.abs(pb[:, 0]) <= half) & (np.abs(pb[:, 1]) <= half) & (pw[:, 2] - ground_z_m <= p.roi_height_m)
    pts = pw[keep]
    if pts.shape[0] < p.dbscan_min_samples:
        return empty
    vox, _ = voxel_downsample(pts, np.zeros(pts.shape[0]), p.voxel_m)
    labels = dbscan(vox, p.dbscan_eps_m, p.dbscan_min_samples)
    sel = labels >= 0
    if not sel.any():
        return empty
    v, lab = vox[sel], labels[sel]
    order = np.argsort(lab, kind="stable")
    v, lab = v[order], lab[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    counts = np.diff(np.r_[starts, lab.size])
    centroid = np.add.reduceat(v, starts, axis=0) / counts[:, None]
    cid = np.repeat(np.arange(starts.size), counts)
    d_xy = np.hypot(v[:, 0] - centroid[cid, 0], v[:, 1] - centroid[cid, 1])
    radius = np.maximum(np.maximum.reduceat(d_xy, starts), 0.5 * p.voxel_m)
    size_xy = np.max(np.maximum.reduceat(v[:, :2], starts, axis=0) - np.minimum.reduceat(v[:, :2], starts, axis=0),
                     axis=1)
    ok = size_xy <= p.max_cluster_size_m
    return centroid[ok], radius[ok]


# -- tracking ---------------------------------------------------------------------------------


@dataclass
class _Track:
    """One track: its filter (state at ``t_s``), last detection (centroid ``last_c`` at
    ``last_det_t``), detection count ``hits``, frames missed since ``misses``, radius ``r`` (m)."""

    id: int
    kf: ConstantVelocityKF
    t_s: float
    last_c: np.ndarray
    last_det_t: float
    r: float
    hits: int = 1
    misses: int = 0


class FappTracker:
    """FAPP's multi-object tracker: per frame predict, greedy nearest-neighbour association within
    ``gate_m``, Kalman update with the [centroid, finite-difference velocity] measurement, birth
    of unmatched clusters, deletion ``delete_after_frames`` frames after the last update. Reads
    the ``fapp`` section of ``config`` and its LiDAR frame period ``frame_period_s`` (s, one over
    ``lidar.rate_hz``)."""

    def __init__(self, config):
        self.p = p = config.fapp
        self.frame_period_s = 1.0 / config.lidar.rate_hz
        self._tracks: list[_Track] = []
        self._next_id = 1
        self.born = 0
        rp, rv = p.meas_noise_pos_m2, p.meas_noise_vel_m2_s2
        self._R_pv = np.diag([rp] * 3 + [rv] * 3)
        self._R_p = np.diag([rp] * 3)
        self._H_pv = np.eye(6)
        self._H_p = np.eye(3, 6)

    def __len__(self) -> int:
        return len(self._tracks)

    @property
    def tracks(self) -> list[_Track]:
        return self._tracks

    def step(self, t_s: float, centroids: np.ndarray, radii: np.ndarray) -> None:
        """Ingest one frame's clusters (centroids (n, 3) m W, radii (n,) m) stamped ``t_s``."""
        p = self.p
        for tr in self._tracks:
            dt = t_s - tr.t_s
            if dt > 0:
                tr.kf.predict(dt, p.process_noise * dt / self.frame_period_s)
                tr.t_s = t_s
        c = np.asarray(centroids, dtype=float).reshape(-1, 3)
        r = np.asarray(radii, dtype=float).reshape(-1)
        matched_c = np.zeros(c.shape[0], dtype=bool)
        matched_t = np.zeros(len(self._tracks), dtype=bool)
        if self._tracks and c.shape[0]:
            pred = np.array([tr.kf.x[:3] for tr in self._tracks])
            dist = np.linalg.norm(pred[:, None, :] - c[None, :, :], axis=2)
            ti, ci = np.nonzero(dist <= p.gate_m)
            for k in np.argsort(dist[ti, ci], kind="stable"):
                a, b = ti[k], ci[k]
                if matched_t[a] or matched_c[b]:
                    continue
                matched_t[a] = matched_c[b] = True
                self._update(self._tracks[a], t_s, c[b], float(r[b]))
        for tr, hit in zip(self._tracks, matched_t):
            if not hit:
                tr.misses += 1
        for b in np.flatnonzero(~matched_c):
            self._tracks.append(_Track(self._next_id, ConstantVelocityKF(c[b], p.meas_noise_pos_m2,
                                                                         p.init_vel_sigma_m_s ** 2),
                                       t_s, c[b].copy(), t_s, float(r[b])))
            self._next_id += 1
            self.born += 1
        self.expire(t_s)

    def _update(self, tr: _Track, t_s: float, c: np.ndarray, r: float) -> None:
        gap = t_s - tr.last_det_t
        if gap > 1e-6:
            z = np.concatenate([c, (c - tr.last_c) / gap])
            tr.kf.update(z, self._R_pv, self._H_pv)
        else:  # a second detection at the same stamp: no velocity to measure
            tr.kf.update(c, self._R_p, self._H_p)
        tr.last_c, tr.last_det_t, tr.r = c.copy(), t_s, r
        tr.hits += 1
        tr.misses = 0

    def expire(self, t_s: float) -> None:
        """Delete the tracks ``delete_after_frames`` frames past their last update: missed frames
        counted, or, when frames stopped coming, that many frame periods (and half one) of time."""
        n, T = self.p.delete_after_frames, self.frame_period_s
        self._tracks = [tr for tr in self._tracks
                        if tr.misses < n and t_s - tr.last_det_t <= (n + 0.5) * T]

    def predicted(self, t_s: float) -> TrackSet:
        """Every track's constant-velocity prediction at ``t_s`` (W), as a TrackSet."""
        if not self._tracks:
            return TrackSet.empty()
        ps, vs = zip(*(tr.kf.mean_at(t_s - tr.t_s) for tr in self._tracks))
        return TrackSet.from_arrays([tr.id for tr in self._tracks], np.array(ps), np.array(vs),
                                    [tr.r for tr in self._tracks])


# -- reaction ---------------------------------------------------------------------------------


def closest_approach(dp_xy: np.ndarray, v_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planar constant-velocity closest approach of obstacles to a robot standing still.

    ``dp_xy`` (n, 2) m: obstacle → robot; ``v_xy`` (n, 2) m/s: the obstacles' velocities (non-zero).
    Returns t_ca (n,) s (negative: the obstacle is receding), the miss distance (n,) m and the miss
    vector w (n, 2) m, from the obstacle's position at t_ca to the robot."""
    dp = np.asarray(dp_xy, dtype=float).reshape(-1, 2)
    v = np.asarray(v_xy, dtype=float).reshape(-1, 2)
    v2 = np.maximum(np.einsum("ij,ij->i", v, v), 1e-12)
    t_ca = np.einsum("ij,ij->i", dp, v) / v2
    w = dp - v * t_ca[:, None]
    return t_ca, np.hypot(w[:, 0], w[:, 1]), w


class Fapp(LidarBaseline):
    """The FAPP baseline: perception source and controller in one (see the module's doc)."""

    name = "fapp"

    def __init__(self, config, rig):
        self.params = config.fapp
        self.robot_radius_m = config.robot.radius_m
        self.base_height_m = config.lidar_tracking.base_height_m  # the ground's depth under the base
        super().__init__(config, rig, max_speed_m_s=self.params.max_speed_m_s)
        self.tracker = FappTracker(config)
        self._target: int | None = None   # track being evaded
        self._side = 1.0                  # +1: step to the left of the target's velocity, -1: right
        self._last_trigger_t = -math.inf  # last tick the trigger held (s)
        self._dir_w = np.zeros(2)         # unit evasion direction in W of the last evading tick
        self.engagements = 0

    # -- perception ---------------------------------------------------------------------------

    def update(self, t_s: float, odometry: Odometry, lidar: LidarFrame | None,
               rgbd: RGBDFrame | None) -> Perception:
        out = super().update(t_s, odometry, lidar, rgbd)
        if self.new_cloud and self.cloud is not None:
            self._ingest(self.cloud)
        self.tracker.expire(t_s)
        return replace(out, lidar=self.tracks(t_s))

    def _ingest(self, cloud: Cloud) -> None:
        ground_z = float(cloud.odometry.p[2]) - self.base_height_m
        centroids, radii = detect_clusters(cloud.points_w, cloud.points_b, ground_z, self.params)
        self.tracker.step(cloud.t_s, centroids, radii)

    def tracks(self, t_s: float) -> TrackSet:
        return self.tracker.predicted(t_s)

    def stats(self) -> dict:
        return {**super().stats(), "fapp_tracks_born": self.tracker.born, "fapp_engagements": self.engagements}

    # -- control ------------------------------------------------------------------------------

    def decide(self, frame: Perception) -> Action:
        p = self.params
        t = float(frame.t)
        robot_xy = np.asarray(frame.robot.p, dtype=float)[:2]
        yaw = float(frame.robot.yaw)
        cand = [tr for tr in self.tracker.tracks if tr.hits >= p.min_updates]
        ids = np.array([tr.id for tr in cand], dtype=np.int64)
        threat = np.zeros(len(cand))
        trig = np.zeros(len(cand), dtype=bool)
        t_ca = miss = w = v_xy = None
        if cand:
            pv = [tr.kf.mean_at(t - tr.t_s) for tr in cand]
            pos_xy = np.array([q[0][:2] for q in pv])
            v_xy = np.array([q[1][:2] for q in pv])
            r = np.array([tr.r for tr in cand])
            t_ca, miss, w = closest_approach(robot_xy - pos_xy, v_xy)
            dynamic = np.hypot(v_xy[:, 0], v_xy[:, 1]) > p.dynamic_speed_m_s
            reach = self.robot_radius_m + r + p.trigger_margin_m
            on_course = dynamic & (t_ca > 0) & (miss < reach)
            # time to contact: when the track first comes within reach of the robot (not its
            # closest approach, which for a 0.6 m/s walker is ~1 s after contact)
            speed = np.maximum(np.hypot(v_xy[:, 0], v_xy[:, 1]), 1e-9)
            t_contact = np.maximum(t_ca - np.sqrt(np.maximum(reach * reach - miss * miss, 0.0)) / speed, 0.0)
            threat = np.where(on_course, p.trigger_ttc_s / (p.trigger_ttc_s + t_contact), 0.0)
            trig = on_course & (t_contact <= p.trigger_ttc_s)

        row = None
        active = self._target is not None and t - self._last_trigger_t <= p.hold_s
        if trig.any():
            rows = np.flatnonzero(trig)
            held = rows[ids[rows] == self._target] if self._target is not None else rows[:0]
            if held.size:
                row = int(held[0])
            else:  # a new engagement: the most imminent trigger, its side chosen once
                row = int(rows[np.argmin(t_ca[rows])])
                self._target = int(ids[row])
                if active:  # taking over from one still held: go on the same way, never back across
                    left = np.array([-v_xy[row][1], v_xy[row][0]])
                    self._side = 1.0 if float(np.dot(left, self._dir_w)) >= 0 else -1.0
                else:
                    self._side = self._choose_side(v_xy[row], w[row], miss[row], yaw)
                self.engagements += 1
            self._last_trigger_t = t
        elif not active:
            self._target = None
            return Action(np.zeros(2), threat=float(threat.max()) if threat.size else 0.0)
        else:
            match = np.flatnonzero(ids == self._target)
            row = int(match[0]) if match.size else None

        if row is not None and np.hypot(*v_xy[row]) > 1e-6:
            u = v_xy[row] / np.hypot(*v_xy[row])
            self._dir_w = self._side * np.array([-u[1], u[0]])
        # else: the target's track is gone or stopped during the hold: keep the last direction
        v_body = world_to_body(self._dir_w * p.max_speed_m_s, yaw)
        return Action(v_body, 0.0, True, self._target, float(threat[row]) if row is not None else 0.0)

    def _choose_side(self, v_xy: np.ndarray, w: np.ndarray, miss: float, yaw: float) -> float:
        """+1 to step to the left of the obstacle's velocity, −1 to its right: the side of its path
        the robot is on (``w``: path → robot), or head-on (miss under ``head_on_miss_m``) the side
        that is the robot's own left."""
        left_of_path = np.array([-v_xy[1], v_xy[0]])
        if miss >= self.params.head_on_miss_m:
            return 1.0 if float(np.dot(w, left_of_path)) >= 0 else -1.0
        robot_left = np.array([-math.sin(yaw), math.cos(yaw)])
        return 1.0 if float(np.dot(robot_left, left_of_path)) >= 0 else -1.0


@register_method("fapp", "FAPP (Lu et al., T-RO): DBSCAN clusters + constant-velocity Kalman tracks on the raw "
                 "MID-360, a fixed TTC trigger and a sidestep away from the predicted collision")
def _factory(config, rig) -> Fapp:
    return Fapp(config, rig)
