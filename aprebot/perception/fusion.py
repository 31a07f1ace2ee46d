"""Which LiDAR track a camera track is (the hand-over of Sec. IV-B, docs/design.md §2).

At every camera frame, each camera track with a 3-D measurement is paired with the LiDAR tracks
(predicted to the frame's time) that pass two gates: the LiDAR track's position projects into
the camera track's box, grown by ``box_margin`` of its size on each side, and the two positions
lie within ``gate_m`` (3-D; horizontally only when the camera could not measure the height).
The Hungarian assignment (``scipy.optimize.linear_sum_assignment``) on the distances picks the
pairs; a pair held for ``confirm_s`` of frames binds the camera track to that LiDAR id. A bound
camera track reports under the LiDAR id, so its state and T^C replace the LiDAR's for the tree,
and keeps the id while it lives, also when the LiDAR loses the object; it is unbound when the
two drift farther apart than ``release_gate_m``, or re-bound when its LiDAR track has died and
another one pairs with it. A LiDAR id passes to a new camera track that pairs with it while the
camera track bound to it goes unmeasured (ByteTrack lost the box and started a new track).

A camera track with no LiDAR partner — not bound, not pairing, no LiDAR track within
``gate_m`` — is an object the LiDAR misses (a thin stick, something under the LiDAR's −7° edge
close in front). It is reported under :func:`camera_only_id`, −(camera track id): LiDAR ids
count up from 1, so the two ranges can never meet; the tree ranks such a track by its T^C.

A bound track's state is the two sensors' combined per axis of the line-of-sight frame of the
camera (:func:`los_frame`: range along the ray from the camera, lateral horizontal across it,
vertical across it in the vertical plane), each estimate weighted by its inverse variance
(:func:`fuse_per_axis`): the camera's depth is noisy along its ray (σ growing with the range
squared, a stereo camera's) and good across it (about a pixel), the LiDAR good in range
(:func:`camera_sigma`, :func:`lidar_sigma`). The camera's variances come from its track model's fit
(:class:`~aprebot.perception.camera.state.MotionFit`), the LiDAR's from the σ of
:func:`lidar_sigma` (the LiDAR tracker does not report its covariance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from aprebot.core.messages import TrackSet

__all__ = ["camera_sigma", "lidar_sigma", "CameraObservation", "Fusion", "camera_only_id", "is_camera_only_id",
           "los_frame", "fuse_per_axis", "camera_state_covariance"]


def camera_only_id(camera_id: int) -> int:
    """The id a camera track with no LiDAR partner is reported under: −``camera_id`` (ByteTrack
    ids and LiDAR ids both count up from 1, so this range is the camera's alone)."""
    if camera_id < 1:
        raise ValueError(f"camera track id must be >= 1, found {camera_id}")
    return -int(camera_id)


def is_camera_only_id(track_id: int) -> bool:
    """Whether ``track_id`` is in the camera-only range (:func:`camera_only_id`)."""
    return int(track_id) < 0


def camera_sigma(fs, d_m: float) -> np.ndarray:
    """(range, lateral, vertical) σ (m) of one camera measurement at ``d_m`` (m) from the camera:
    along the ray ``camera_range_m`` + ``camera_range_per_m2``·d², across it ``camera_across_m`` +
    ``camera_across_rad``·d (``fs``: the ``fusion`` section)."""
    across = fs.camera_across_m + fs.camera_across_rad * d_m
    return np.array([fs.camera_range_m + fs.camera_range_per_m2 * d_m * d_m, across, across])


def lidar_sigma(fs, d_m: float) -> np.ndarray:
    """(range, lateral, vertical) σ (m) of a LiDAR track's position at ``d_m`` (m) from the camera:
    ``lidar_range_m`` along the ray, ``lidar_across_m`` + ``lidar_across_rad``·d across it (``fs``:
    the ``fusion`` section)."""
    across = fs.lidar_across_m + fs.lidar_across_rad * d_m
    return np.array([fs.lidar_range_m, across, across])


def los_frame(ray: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose columns are the line-of-sight axes in W for ``ray`` (3,) (camera →
    object): range (along the ray), lateral (horizontal, across it), vertical (across it, up)."""
    r = np.asarray(ray, dtype=float)
    n = float(np.linalg.norm(r))
    e_r = r / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])
    e_l = np.cross([0.0, 0.0, 1.0], e_r)
    m = float(np.linalg.norm(e_l))
    e_l = e_l / m if m > 1e-6 else np.array([0.0, 1.0, 0.0])
    return np.stack([e_r, e_l, np.cross(e_r, e_l)], axis=1)


def fuse_per_axis(x_a: np.ndarray, var_a: np.ndarray, x_b: np.ndarray, var_b: np.ndarray,
                  R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-variance combination, axis by axis of the frame ``R`` (columns in W), of the
    estimates ``x_a``, ``x_b`` (3,) in W with variances ``var_a``, ``var_b`` (3,) along those
    axes (inf: that estimate says nothing there); the combined (3,) in W and its variances."""
    ya, yb = R.T @ np.asarray(x_a, dtype=float), R.T @ np.asarray(x_b, dtype=float)
    wa = np.where(np.isfinite(var_a), 1.0 / np.maximum(var_a, 1e-12), 0.0)
    wb = np.where(np.isfinite(var_b), 1.0 / np.maximum(var_b, 1e-12), 0.0)
    w = wa + wb
    with np.errstate(invalid="ignore", divide="ignore"):
        y = np.where(w > 0, (wa * ya + wb * yb) / np.where(w > 0, w, 1.0), 0.5 * (ya + yb))
        var = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), np.inf)
    return R @ y, var


def camera_state_covariance(fit, t_s: float, sigma_meas: np.ndarray,
                            unknown_velocity_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Variances (3,) along the line-of-sight axes of a camera track's position and velocity at
    ``t_s``: its fit (:class:`~aprebot.perception.camera.state.MotionFit`) with the σ (3,) m of
    one measurement along those axes; a velocity not yet measured has σ ``unknown_velocity_m_s``."""
    s2 = np.asarray(sigma_meas, dtype=float) ** 2
    dt = float(t_s) - fit.t_s
    if np.isfinite(fit.c_vv):
        var_v = fit.c_vv * s2
        var_p = (fit.c_pp + 2.0 * fit.c_pv * dt) * s2 + var_v * dt * dt
    else:
        var_v = np.full(3, unknown_velocity_m_s ** 2)
        var_p = fit.c_pp * s2 + var_v * dt * dt
    return np.maximum(var_p, 1e-12), var_v


@dataclass(frozen=True)
class CameraObservation:
    """A camera track measured in this frame: its box (x1, y1, x2, y2 px), its 3-D reference
    point ``p`` (3,) m in W and whether its height was measured."""

    id: int
    xyxy: np.ndarray
    p: np.ndarray
    z_measured: bool = True


class Fusion:
    """The camera-track → LiDAR-id bindings, updated at each camera frame. Settings: the
    ``fusion`` section ``fs`` at ``rate_hz`` (Hz, ``camera.rate_hz``), which makes ``confirm_s``
    and ``camera_only_min_s`` camera frames (:attr:`confirm_frames`,
    :attr:`camera_only_min_frames`: at least 1)."""

    def __init__(self, fs, rate_hz: float):
        self.fs = fs
        self.confirm_frames = max(1, round(fs.confirm_s * rate_hz))
        self.camera_only_min_frames = max(1, round(fs.camera_only_min_s * rate_hz))
        self.bound: dict[int, int] = {}  # camera track id -> LiDAR track id
        self._pending: dict[int, tuple[int, int]] = {}  # camera id -> (LiDAR id, frames held)
        self.counts = {"binds": 0, "unbinds": 0, "rebinds": 0}

    def forget(self, camera_id: int) -> None:
        """The camera track has ended."""
        self.bound.pop(camera_id, None)
        self._pending.pop(camera_id, None)

    def update(self, observations: list[CameraObservation], lidar: TrackSet, project) -> dict[int, int]:
        """Update the bindings from this frame's ``observations`` and the LiDAR tracks at the frame's
        time; ``project(p_world (n, 3)) -> (uv (n, 2) px, in_front (n,) bool)``. Returns the
        bindings {camera id: LiDAR id}."""
        prm = self.fs
        lidar_alive = set(lidar.ids.tolist())
        obs_by_id = {o.id: o for o in observations}
        for cid, lid in list(self.bound.items()):  # drifting pairs come apart
            o, row = obs_by_id.get(cid), lidar.index_of(lid)
            if o is not None and row is not None and _distance(o, lidar.p[row]) > prm.release_gate_m:
                del self.bound[cid]
                self.counts["unbinds"] += 1
        # a LiDAR id is taken by a live binding whose camera track was measured now; one whose camera
        # track was not (ByteTrack lost it and may have restarted it under a new id) can pass on
        taken = {lid for cid, lid in self.bound.items() if lid in lidar_alive and cid in obs_by_id}
        free_obs = [o for o in observations if self.bound.get(o.id) not in lidar_alive]
        free_rows = [k for k, lid in enumerate(lidar.ids.tolist()) if lid not in taken]
        pairs = self._assign(free_obs, lidar, free_rows, project)
        paired = set()
        for o, row in pairs:
            lid = int(lidar.ids[row])
            paired.add(o.id)
            prev_lid, held = self._pending.get(o.id, (None, 0))
            held = held + 1 if prev_lid == lid else 1
            self._pending[o.id] = (lid, held)
            if held >= self.confirm_frames:
                self.counts["rebinds" if o.id in self.bound else "binds"] += 1
                for other in [c for c, b in self.bound.items() if b == lid and c != o.id]:
                    del self.bound[other]  # the id passes to the camera track that sees the object now
                self.bound[o.id] = lid
                self._pending.pop(o.id, None)
        for o in free_obs:
            if o.id not in paired:
                self._pending.pop(o.id, None)
        return dict(self.bound)

    def pairing(self, camera_id: int) -> bool:
        """Whether the camera track is pairing with a LiDAR track (held, not yet bound)."""
        return camera_id in self._pending

    def has_partner(self, camera_id: int, p: np.ndarray, z_measured: bool, lidar: TrackSet) -> bool:
        """Whether the camera track at ``p`` (3,) m, W has a LiDAR partner: it is bound, pairing,
        or a LiDAR track lies within ``gate_m`` of it (horizontally when its height is not
        measured)."""
        if camera_id in self.bound or camera_id in self._pending:
            return True
        if not len(lidar):
            return False
        d = lidar.p - np.asarray(p, dtype=float)
        if not z_measured:
            d = d[:, :2]
        return bool(np.einsum("ij,ij->i", d, d).min() <= self.fs.gate_m ** 2)

    def _assign(self, obs: list[CameraObservation], lidar: TrackSet, rows: list[int], project):
        """Gated Hungarian assignment of observations to LiDAR rows: [(observation, row)]."""
        if not obs or not rows:
            return []
        prm = self.fs
        p = lidar.p[rows]
        uv, front = project(p)
        cost = np.full((len(obs), len(rows)), np.inf)
        for i, o in enumerate(obs):
            x1, y1, x2, y2 = (float(c) for c in o.xyxy)
            mx, my = prm.box_margin * (x2 - x1), prm.box_margin * (y2 - y1)
            with np.errstate(invalid="ignore"):
                inside = front & (uv[:, 0] >= x1 - mx) & (uv[:, 0] <= x2 + mx) & (uv[:, 1] >= y1 - my) & (uv[:, 1] <= y2 + my)
            d = np.array([_distance(o, q) for q in p])
            ok = inside & (d <= prm.gate_m)
            cost[i, ok] = d[ok]
        big = 1e6
        finite = np.where(np.isfinite(cost), cost, big)
        r_idx, c_idx = linear_sum_assignment(finite)
        return [(obs[i], rows[j]) for i, j in zip(r_idx, c_idx) if finite[i, j] < big]


def _distance(o: CameraObservation, q: np.ndarray) -> float:
    """Camera–LiDAR distance (m): 3-D, or horizontal when the camera did not measure the height."""
    d = np.asarray(o.p, dtype=float) - np.asarray(q, dtype=float)
    return float(np.linalg.norm(d if o.z_measured else d[:2]))
