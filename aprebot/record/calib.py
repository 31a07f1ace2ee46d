"""``aprebot calib check FILE.mcap``: is the LiDAR–camera extrinsic right, and are the clocks aligned?

For every RGB-D frame the project's detector finds the people and balls (boxes), and the aligned
depth gives each box's range (the median depth of its central third). LiDAR points stamped near
the frame (each point's own time, shifted by a trial offset δ) are placed in the world with the
odometry pose at their time, then in the camera with the pose at the frame's time and the rig's
extrinsics, and projected. A box's LiDAR points are those projected within the box grown by half
its size whose camera depth is within ``depth_gate_m`` of the box's range. Per box this gives:

- the **in-box fraction**: how many of its LiDAR points land inside the box itself;
- the **reprojection error** (px): from the centroid of its projected LiDAR points to the box
  centre, horizontally (a person's or ball's box centre is the centre of its points across; the
  vertical centre depends on how much of the body the LiDAR's −7°…52° field reaches, so only the
  horizontal error is scored; the vertical one is reported).

The offset δ that minimises the mean horizontal error over boxes (a grid over ±``max_offset_s``,
10 ms steps) is the LiDAR-to-camera clock offset: a LiDAR stamp plus δ is the camera clock. It is
only observable while something moves in the image (an object walking across, the robot turning);
the report gives the error curve and how many boxes decided it. A healthy rig: in-box ≥ 0.8,
horizontal error a few px, |δ| ≤ 10 ms.
"""

from __future__ import annotations

import math

import numpy as np

from aprebot.core.transforms import Transform
from aprebot.perception.lidar.frontend import PoseBuffer

__all__ = ["calib_check", "format_calib", "CalibBox"]

_LABELS = ("human", "ball")
_BIN_S = 0.005  # LiDAR points within one 5 ms bin share the pose of its centre time
#: A clock offset is reported only when it lowers the horizontal reprojection error by this much (px).
CLOCK_GAIN_PX = 0.5


class CalibBox:
    """One detected box of one RGB-D frame: stamp ``t_s``, ``xyxy`` px, ``label``, range ``z_m``
    (median depth of its central third), the camera pose W ← optical at ``t_s``."""

    __slots__ = ("t_s", "xyxy", "label", "z_m", "world_from_camera")

    def __init__(self, t_s, xyxy, label, z_m, world_from_camera):
        self.t_s, self.xyxy, self.label, self.z_m, self.world_from_camera = t_s, xyxy, label, z_m, world_from_camera


def _box_range(depth_m: np.ndarray, xyxy) -> float | None:
    h, w = depth_m.shape
    x1, y1, x2, y2 = xyxy
    cx0, cx1 = int(max(0, x1 + (x2 - x1) / 3)), int(min(w, x2 - (x2 - x1) / 3))
    cy0, cy1 = int(max(0, y1 + (y2 - y1) / 3)), int(min(h, y2 - (y2 - y1) / 3))
    patch = depth_m[cy0:cy1, cx0:cx1]
    patch = patch[np.isfinite(patch) & (patch > 0)]
    return float(np.median(patch)) if patch.size >= 4 else None


def calib_check(recording, rig, *, max_offset_s: float = 0.2, step_s: float = 0.01, window_s: float = 0.03,
                depth_gate_m: float = 0.6, detector=None, config=None) -> dict:
    """The report (see the module doc) of ``recording`` with the sensor ``rig`` (its extrinsics
    are what is checked). ``window_s``: LiDAR points within ± this of the frame (after δ) count."""
    from aprebot.config import load_config

    config = config or load_config()
    if detector is None:
        from aprebot.perception.camera.detector import build_detector

        detector = build_detector(config)
    floor_below_base_m = config.lidar_tracking.base_height_m - 0.08  # points below this are the floor
    # gather boxes, then for each box the LiDAR points of all frames within the search span
    poses = PoseBuffer(horizon_s=1e9)
    frames = {"rgbd": 0, "lidar": 0}
    lidar_frames: list[tuple[np.ndarray, np.ndarray]] = []
    rgbd = []
    for m in recording.messages({"odom", "lidar", "rgbd"}):
        if m.role == "odom":
            poses.add(m.value)
        elif m.role == "lidar":
            f = m.value
            frames["lidar"] += 1
            if len(f):
                t_abs = f.t_s + np.where(np.isfinite(f.t_offset_s), f.t_offset_s, 0.0).astype(np.float64)
                ok = np.all(np.isfinite(f.points), axis=1)
                lidar_frames.append((t_abs[ok], np.asarray(f.points[ok], dtype=np.float64)))
        elif m.role == "rgbd":
            frames["rgbd"] += 1
            rgbd.append(m.value)
    report = {"frames": frames, "problems": dict(recording.problems), "max_offset_s": max_offset_s}
    if not len(poses) or not rgbd or not lidar_frames:
        report.update(pairs=0, verdict="cannot check: the recording needs odometry, RGB-D and LiDAR frames")
        return report
    boxes = []
    for f in rgbd:
        det = detector.detect(f.rgb)
        R, p = poses.at(np.array([f.t_s]))
        wfc = Transform(R[0], p[0]).compose(rig.body_from_camera)
        for xyxy, label in zip(det.xyxy, det.label):
            if label in _LABELS:
                z = _box_range(f.depth_m, xyxy)
                if z is not None:
                    boxes.append((CalibBox(f.t_s, np.asarray(xyxy, dtype=float), label, z, wfc), f.intrinsics))
    report["boxes"] = len(boxes)
    if not boxes:
        report.update(pairs=0, verdict="cannot check: no person or ball detected in the camera frames")
        return report
    t_all = np.concatenate([t for t, _ in lidar_frames])
    p_all = np.concatenate([p for _, p in lidar_frames])
    order = np.argsort(t_all, kind="stable")
    t_all, p_all = t_all[order], p_all[order]
    b_all = rig.body_from_lidar.apply(p_all)  # the points in B: the same for every offset
    offsets = np.round(np.arange(-max_offset_s, max_offset_s + step_s / 2, step_s), 6)
    # one pose per 5 ms bin is plenty at these speeds: every bin a shifted point can fall in, once
    k0 = int(np.floor((t_all[0] - max_offset_s - window_s) / _BIN_S)) - 1
    k1 = int(np.ceil((t_all[-1] + max_offset_s + window_s) / _BIN_S)) + 1
    R_bin, p_bin = poses.at(np.arange(k0, k1 + 1) * _BIN_S)
    per_offset = []
    for delta in offsets:
        per_offset.append(_score(boxes, t_all, b_all, (k0, R_bin, p_bin), float(delta), window_s, depth_gate_m,
                                 floor_below_base_m))
    errs = np.array([s["h_err_px"] if s["pairs"] else np.inf for s in per_offset])
    best = int(np.argmin(errs))
    zero = int(np.argmin(np.abs(offsets)))
    at0, atb = per_offset[zero], per_offset[best]
    report.update(
        pairs=at0["pairs"],
        at_zero_offset=at0,
        best_offset_s=float(offsets[best]) if math.isfinite(errs[best]) else None,
        at_best_offset=atb,
        curve=[{"offset_s": float(o), "h_err_px": s["h_err_px"], "pairs": s["pairs"]} for o, s in zip(offsets, per_offset)],
    )
    report["verdict"] = _verdict(report)
    return report


def _score(boxes, t_all, b_all, bin_poses, delta: float, window_s: float, gate_m: float,
           floor_below_base_m: float) -> dict:
    """Mean in-box fraction and reprojection errors over the boxes with ≥ 5 LiDAR points, with
    LiDAR times shifted by ``delta`` (s). ``b_all`` are the points in B, ``bin_poses`` (first
    bin k0, R (n, 3, 3), p (n, 3)) the poses W ← B of the 5 ms bins from k0·5 ms on."""
    fr, herr, verr = [], [], []
    k0, R_bin, p_bin = bin_poses
    for box, intr in boxes:
        lo, hi = np.searchsorted(t_all, [box.t_s - delta - window_s, box.t_s - delta + window_s])
        if hi - lo < 5:
            continue
        k = np.round((t_all[lo:hi] + delta) / _BIN_S).astype(np.int64) - k0
        R, p = R_bin[k], p_bin[k]
        pw = np.einsum("nij,nj->ni", R, b_all[lo:hi]) + p
        pc = box.world_from_camera.inverse().apply(pw)
        front = (pc[:, 2] > 0.1) & (pw[:, 2] > p[:, 2] - floor_below_base_m)
        pc = pc[front]
        if pc.shape[0] < 5:
            continue
        uv = intr.project(pc)
        seen = (uv[:, 0] >= 0) & (uv[:, 0] <= intr.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= intr.height - 1)
        uv, pc = uv[seen], pc[seen]  # a point out of the image cannot be in a box
        x1, y1, x2, y2 = box.xyxy
        mx, my = 0.5 * (x2 - x1), 0.5 * (y2 - y1)
        near = ((uv[:, 0] >= x1 - mx) & (uv[:, 0] <= x2 + mx) & (uv[:, 1] >= y1 - my) & (uv[:, 1] <= y2 + my)
                & (np.abs(pc[:, 2] - box.z_m) <= gate_m))
        if near.sum() < 5:
            continue
        q = uv[near]
        inside = (q[:, 0] >= x1) & (q[:, 0] <= x2) & (q[:, 1] >= y1) & (q[:, 1] <= y2)
        fr.append(float(inside.mean()))
        herr.append(abs(float(q[:, 0].mean()) - 0.5 * (x1 + x2)))
        verr.append(float(q[:, 1].mean()) - 0.5 * (y1 + y2))
    if not fr:
        return {"pairs": 0, "in_box": None, "h_err_px": None, "v_offset_px": None}
    return {"pairs": len(fr), "in_box": round(float(np.mean(fr)), 3), "h_err_px": round(float(np.mean(herr)), 2),
            "v_offset_px": round(float(np.median(verr)), 1)}


def _verdict(r: dict) -> str:
    b = r.get("at_zero_offset") or {}
    if not b.get("pairs"):
        return "cannot check: no box had 5 LiDAR points near it"
    notes = []
    if b["in_box"] is not None and b["in_box"] < 0.8:
        notes.append(f"only {b['in_box']:.0%} of the LiDAR points on the objects land in their boxes: check the "
                     "extrinsics (robot.lidar_mount_*, robot.camera_mount_xyz_m, robot.camera_pitch_rad)")
    if b["h_err_px"] is not None and b["h_err_px"] > 8:
        notes.append(f"horizontal reprojection error {b['h_err_px']:.1f} px: check the mounts' yaw and the intrinsics")
    off = r.get("best_offset_s")
    gain = (b["h_err_px"] or 0) - (r["at_best_offset"]["h_err_px"] or 0) if off is not None else 0.0
    # an offset that lowers the error by less than CLOCK_GAIN_PX is a tie, not a clock problem
    if off is not None and abs(off) > 0.015 and gain >= CLOCK_GAIN_PX:
        notes.append(f"the streams align best with the LiDAR {off * 1e3:+.0f} ms (error {gain:.1f} px lower): "
                     "check the clocks (PTP/host time of the Livox driver, the RealSense global time)")
    return "ok" if not notes else "; ".join(notes)


def format_calib(r: dict) -> str:
    lines = [f"frames: {r['frames']['lidar']} LiDAR, {r['frames']['rgbd']} RGB-D; boxes (people, balls): "
             f"{r.get('boxes', 0)}"]
    if r.get("pairs"):
        a, b = r["at_zero_offset"], r["at_best_offset"]
        lines.append(f"at offset 0:      {a['pairs']} boxes, in-box {a['in_box']:.2f}, horizontal error "
                     f"{a['h_err_px']:.1f} px, vertical offset {a['v_offset_px']:+.1f} px")
        lines.append(f"best LiDAR→camera offset {r['best_offset_s'] * 1e3:+.0f} ms (searched ±{r['max_offset_s'] * 1e3:.0f} ms):"
                     f" {b['pairs']} boxes, in-box {b['in_box']:.2f}, horizontal error {b['h_err_px']:.1f} px")
    if r.get("problems"):
        lines.append("skipped (counted): " + ", ".join(f"{k} {v}" for k, v in r["problems"].items()))
    lines.append(f"verdict: {r['verdict']}")
    return "\n".join(lines)
