"""The body trajectories of the robot's evasive motions, measured once, for the planner to
predict clearances with (docs/design.md §7).

:class:`MotionTable` reads ``aprebot/models/motions.npz`` (made by ``aprebot train motions``
in the MuJoCo Go2 from many entry states; its card ``motions.md`` holds its sha256, checked
when it loads). For each candidate motion ``c`` — a skill at a direction and intensity, or the
walking policy's full-speed step in a direction — and each entry-state bin ``b`` (the robot's
measured body-frame velocity (vx, vy) m/s and yaw rate ω rad/s when the motion starts) it
holds the real-size body's axis-aligned box at every control tick ``k`` after the start:

``pose[c, b, k] = (dx, dy, dψ)`` (m, m, rad), the base at t = (k + 1)·``dt_s`` after the start
in the **start frame** S (origin at the base's (x, y) when the motion started, x along the
heading it had then), and ``box[c, b, k] = (x_min, x_max, y_min, y_max, z_min, z_max)`` m, the
body then in the base's own heading frame (x, y relative to the base, z the height above the
floor). The box bounds every vertex of the body's convex hulls (the same hulls an obstacle
meets in the simulator). ``support[c, b, k, d]`` (m) is the body's outline in the same frame as a
16-sided polygon: the largest (x, y)·u_d over the hull vertices for each direction u_d of
:data:`SUPPORT_DIRECTIONS` (the box's corners are empty for a body approached on a diagonal; the
outline is not). ``stand_box`` and ``stand_support`` are the standing body's. ``fell[c, b]`` is the share of the measurements in which the motion fell,
``energy_j[c, b]`` the mean joint energy Σ|τ·q̇|·dt over it (J).

:func:`point_box_distance` is the clearance geometry the planner evaluates every tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aprebot.core.skills import SkillCommand

__all__ = ["MotionTable", "MotionTableError", "builtin_motions_path", "point_box_distance", "point_body_distance",
           "SUPPORT_DIRECTIONS", "TABLE_VERSION"]

#: The layout this runtime reads (``aprebot train motions`` writes it into the file).
TABLE_VERSION = 3
#: The directions (D, 2) of the body's support values, unit vectors at 22.5° steps (base frame).
SUPPORT_DIRECTIONS = np.stack([np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8)], axis=1)


class MotionTableError(RuntimeError):
    """The motion table is missing, unreadable, damaged or of another layout."""


def builtin_motions_path() -> Path:
    """``aprebot/models/motions.npz`` (shipped with the package)."""
    return Path(__file__).resolve().parents[2] / "models" / "motions.npz"


@dataclass(frozen=True)
class MotionTable:
    """Measured body trajectories (see the module's doc). Arrays: ``names`` (C,), ``kinds`` (C,)
    'skill' or 'walk', ``commands`` (C,) SkillCommand or None, ``v_body`` (C, 2) m/s (walks),
    ``bins`` (B, 3) mean entry (vx m/s, vy m/s, ω rad/s) per bin, ``pose`` (C, B, T, 3) m, m, rad,
    ``box`` (C, B, T, 6) m,
    ``fell`` (C, B), ``energy_j`` (C, B) J, ``duration_s`` (C,) s (a skill's length; a walk's
    is the table's), ``stand_box`` (6,) m, ``dt_s`` s."""

    names: tuple[str, ...]
    kinds: tuple[str, ...]
    commands: tuple[SkillCommand | None, ...]
    v_body: np.ndarray
    bins: np.ndarray
    pose: np.ndarray
    box: np.ndarray
    support: np.ndarray
    fell: np.ndarray
    energy_j: np.ndarray
    duration_s: np.ndarray
    stand_box: np.ndarray
    stand_support: np.ndarray
    dt_s: float
    path: str = ""

    @property
    def horizon_s(self) -> float:
        return self.box.shape[2] * self.dt_s

    def bin_of(self, v_body_xy, yaw_rate_rad_s: float) -> int:
        """The bin nearest to an entry (vx, vy) m/s body and ω rad/s (ω weighed at 0.4 m/s per rad/s)."""
        d = ((self.bins[:, 0] - float(v_body_xy[0])) ** 2 + (self.bins[:, 1] - float(v_body_xy[1])) ** 2
             + (0.4 * (self.bins[:, 2] - float(yaw_rate_rad_s))) ** 2)
        return int(np.argmin(d))

    @classmethod
    def load(cls, path: str | Path = "builtin") -> "MotionTable":
        """The table at ``path`` ('builtin': the shipped one, its sha256 checked against its card);
        :class:`MotionTableError` naming the file and what is wrong."""
        from aprebot.core.model_hash import check_model_hash

        p = builtin_motions_path() if str(path) == "builtin" else Path(path)
        if not p.is_file():
            raise MotionTableError(f"{p}: no such motion table (make it with `aprebot train motions`)")
        check_model_hash(p, MotionTableError, required=p == builtin_motions_path())
        try:
            with np.load(p, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError) as exc:
            raise MotionTableError(f"{p}: not a readable motion table ({str(exc)[:80]})") from None
        need = ("version", "names", "kinds", "skill", "direction", "intensity", "v_body", "bins", "pose", "box", "support", "stand_support", "fell",
                "energy_j", "duration_s", "stand_box", "dt_s")
        missing = [k for k in need if k not in arrays]
        if missing:
            raise MotionTableError(f"{p}: lacks {', '.join(missing)}")
        if int(arrays["version"]) != TABLE_VERSION:
            raise MotionTableError(f"{p}: table layout {int(arrays['version'])}, this runtime reads {TABLE_VERSION}")
        box = np.asarray(arrays["box"], dtype=float)
        c, b = len(arrays["names"]), len(arrays["bins"])
        if box.ndim != 4 or box.shape[:2] != (c, b) or box.shape[3] != 6 or not np.all(np.isfinite(box)):
            raise MotionTableError(f"{p}: 'box' must be finite with shape ({c}, {b}, T, 6), found {box.shape}")
        pose = np.asarray(arrays["pose"], dtype=float)
        if pose.shape != box.shape[:3] + (3,) or not np.all(np.isfinite(pose)):
            raise MotionTableError(f"{p}: 'pose' must be finite with shape {box.shape[:3] + (3,)}, found {pose.shape}")
        support = np.asarray(arrays["support"], dtype=float)
        stand_support = np.asarray(arrays["stand_support"], dtype=float)
        d = len(SUPPORT_DIRECTIONS)
        if support.shape != box.shape[:3] + (d,) or stand_support.shape != (d,) or not (
                np.all(np.isfinite(support)) and np.all(np.isfinite(stand_support))):
            raise MotionTableError(f"{p}: 'support' must be finite with shape {box.shape[:3] + (d,)}, found "
                                   f"{support.shape}")
        commands = []
        for k in range(c):
            if str(arrays["kinds"][k]) == "skill":
                try:
                    commands.append(SkillCommand(str(arrays["skill"][k]), float(arrays["direction"][k]),
                                                 float(arrays["intensity"][k])))
                except ValueError as exc:
                    raise MotionTableError(f"{p}: motion {arrays['names'][k]}: {exc}") from None
            else:
                commands.append(None)
        dt = float(arrays["dt_s"])
        if not (math.isfinite(dt) and 0 < dt < 1):
            raise MotionTableError(f"{p}: dt_s must be in (0, 1) s, found {dt}")
        return cls(tuple(str(n) for n in arrays["names"]), tuple(str(k) for k in arrays["kinds"]), tuple(commands),
                   np.asarray(arrays["v_body"], dtype=float).reshape(c, 2), np.asarray(arrays["bins"], dtype=float),
                   pose, box, support, np.asarray(arrays["fell"], dtype=float), np.asarray(arrays["energy_j"], dtype=float),
                   np.asarray(arrays["duration_s"], dtype=float), np.asarray(arrays["stand_box"], dtype=float),
                   stand_support, dt, str(p))


def point_box_distance(q: np.ndarray, box: np.ndarray, planar: bool = False) -> np.ndarray:
    """Distance (m) from points ``q`` (..., 3) to boxes ``box`` (..., 6) = (x_min, x_max, y_min,
    y_max, z_min, z_max), broadcast; 0 inside. ``planar``: the height is ignored (a person, who
    spans every height the body has)."""
    dx = np.maximum(np.maximum(box[..., 0] - q[..., 0], q[..., 0] - box[..., 1]), 0.0)
    dy = np.maximum(np.maximum(box[..., 2] - q[..., 1], q[..., 1] - box[..., 3]), 0.0)
    if planar:
        return np.sqrt(dx * dx + dy * dy)
    dz = np.maximum(np.maximum(box[..., 4] - q[..., 2], q[..., 2] - box[..., 5]), 0.0)
    return np.sqrt(dx * dx + dy * dy + dz * dz)


def point_body_distance(q: np.ndarray, support: np.ndarray, box: np.ndarray, planar: bool = False) -> np.ndarray:
    """Distance (m, 0 inside) from points ``q`` (..., 3) to bodies given by their outline
    ``support`` (..., D) (support values along :data:`SUPPORT_DIRECTIONS`, in the points' frame)
    and their height span ``box[..., 4:6]``, broadcast. In the plane it is the largest of the
    distances to the outline's sides, a lower bound of the true distance (exact off a side, short
    off a corner by at most 1 − cos 11.25° ≈ 2 %): a clearance read from it is never optimistic.
    ``planar``: the height is ignored (a person)."""
    proj = q[..., 0:1] * SUPPORT_DIRECTIONS[:, 0] + q[..., 1:2] * SUPPORT_DIRECTIONS[:, 1]  # (..., D)
    d_xy = np.max(proj - support, axis=-1)
    if planar:
        return np.maximum(d_xy, 0.0)
    dz = np.maximum(box[..., 4] - q[..., 2], q[..., 2] - box[..., 5])
    out = np.sqrt(np.maximum(d_xy, 0.0) ** 2 + np.maximum(dz, 0.0) ** 2)
    return out
