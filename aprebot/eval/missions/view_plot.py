"""The live view's data at one tick as a PNG, drawn with matplotlib (the picture in docs/real-robot.md: the
rerun viewer cannot be screenshotted headless): a top-down map, the camera image and a timeline.

It reads the same per-tick JSON objects as the live view (:func:`aprebot.record.tick.describe_tick`,
W frame, SI units), from a recording (``aprebot view FILE.mcap --png OUT.png``) or a test.
:func:`timeline_panel` is also the timeline under ``trajectory.png``'s map
(:func:`aprebot.eval.missions.plot.plot_trajectory`).

matplotlib is imported lazily and drawn through its Agg canvas on a bare ``Figure`` (no pyplot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aprebot.core.physics import CONTROL_PERIOD_S
from aprebot.view import behaviour_rgb, forecast_label, height_rgb, merged_tracks, target_layers, threat_of, threat_rgb

__all__ = ["Timeline", "plot_view", "timeline_panel", "highest_threat_index", "index_at_time"]

#: Velocity arrows show where a track is this many seconds ahead (as in the live view).
ARROW_S = 0.5
#: Half width (m) of the map's window at least; tracks within FOCUS_M of the robot widen it.
MIN_HALF_M = 2.5
FOCUS_M = 6.0
#: Body box of the Go2 (half extents x, y, m) drawn at the robot's pose.
BODY_HALF_M = (0.35, 0.155)
#: At most this many cloud points are drawn (a random subset, fixed seed).
MAX_CLOUD = 20000



def world_axes(ax, centre, half: float) -> None:
    """A square top-down window of half-width ``half`` m around ``centre`` (x, y) in the world
    frame, equal axes, labelled, with a light grid."""
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m] (world)")
    ax.set_ylabel("y [m] (world)")
    ax.grid(True, alpha=0.3)

def _hex(rgb) -> tuple[float, float, float]:
    return tuple(c / 255.0 for c in rgb)


@dataclass(frozen=True)
class Timeline:
    """The decision over time: ``t_s`` (n,) s, ``threat_lidar`` T^L, ``threat`` T (T^C when the
    camera has the target), ``beta`` β, ``distance_m`` to the target (m, horizontal from the
    robot's base; NaN with none) and the ``behaviour`` names, all per tick.

    ``distance_kind`` says what ``distance_m`` measures: ``measured``, the target as perceived at
    the tick; ``target``, the state the tree acted on, from a log or recording that does not hold
    the measured state (then the forecast, when the run forecast). ``distance_forecast_m`` (NaN
    where unknown or not forecast) is the distance to the forecast the tree acts on, ``horizon_s``
    its horizon (s; None: unknown)."""

    t_s: np.ndarray
    threat_lidar: np.ndarray
    threat: np.ndarray
    beta: np.ndarray
    distance_m: np.ndarray
    behaviour: tuple[str, ...]
    distance_forecast_m: np.ndarray | None = None
    distance_kind: str = "target"
    horizon_s: float | None = None

    @staticmethod
    def from_log(t_s, decisions, targets=None) -> "Timeline":
        """From a mission log: ``t_s``, the :class:`~aprebot.core.messages.Decision` per tick and the
        target per tick (None: no target; ``targets`` None: none known): a
        :class:`~aprebot.robot.mission.TargetView` or a record's target object
        (:func:`aprebot.view.target_dict`). The measured distance is the target's
        ``distance_now_m`` where it has one."""
        n = len(decisions)
        targets = targets if targets is not None else [None] * n
        near, far, kind, horizon = _distances([g if g is None or isinstance(g, dict) else _target_fields(g)
                                               for g in targets[:n]])
        return Timeline(np.asarray(t_s, dtype=float)[:n],
                        np.array([d.threat_lidar for d in decisions], dtype=float),
                        np.array([d.threat for d in decisions], dtype=float),
                        np.array([d.beta for d in decisions], dtype=float),
                        near, tuple(d.behaviour for d in decisions), far, kind, horizon)

    @staticmethod
    def from_records(ticks: list[dict]) -> "Timeline":
        """From tick JSON objects (a recording's ``/aprebot/tick`` messages)."""
        vals = np.array([threat_of(r) for r in ticks], dtype=float).reshape(-1, 3)
        near, far, kind, horizon = _distances([r.get("target") or None for r in ticks])
        return Timeline(np.array([r["t"] for r in ticks], dtype=float), vals[:, 0], vals[:, 1], vals[:, 2], near,
                        tuple((r.get("decision") or {}).get("behaviour", "") for r in ticks), far, kind, horizon)

    @property
    def distance_label(self) -> str:
        """The legend of ``distance_m``."""
        return "distance to target, measured [m]" if self.distance_kind == "measured" else "distance to target [m]"

    @property
    def forecast_label(self) -> str:
        """The legend of ``distance_forecast_m``."""
        return f"distance to {forecast_label(self.horizon_s)} [m]"


def _target_fields(g) -> dict:
    """The fields of a TargetView that :func:`_distances` reads (the measured ones where it has them)."""
    out = {"distance_m": g.distance_m}
    if getattr(g, "distance_now_m", None) is not None:
        out.update(p_now=True, distance_now_m=g.distance_now_m, predicted=bool(getattr(g, "predicted", True)),
                   horizon_s=getattr(g, "horizon_s", None))
    return out


def _distances(targets: list) -> tuple:
    """(distance_m, distance_forecast_m, distance_kind, horizon_s) of per-tick target objects
    (None: no target), :class:`Timeline`'s fields."""
    measured = any(g is not None and "p_now" in g for g in targets)
    near, far, horizon = [], [], None
    for g in targets:
        if g is None:
            near.append(np.nan)
            far.append(np.nan)
            continue
        now = "p_now" in g
        d = g.get("distance_now_m") if now else g.get("distance_m")
        near.append(np.nan if d is None else float(d))
        fc = now and g.get("predicted") and g.get("distance_m") is not None
        far.append(float(g["distance_m"]) if fc else np.nan)
        if fc and horizon is None and g.get("horizon_s") is not None:
            horizon = float(g["horizon_s"])
    return (np.array(near, dtype=float).reshape(-1), np.array(far, dtype=float).reshape(-1),
            "measured" if measured else "target", horizon)


def _runs(labels) -> list[tuple[int, int, str]]:
    """Contiguous runs (start, end exclusive, label) of a sequence."""
    out, start = [], 0
    for i in range(1, len(labels) + 1):
        if i == len(labels) or labels[i] != labels[start]:
            out.append((start, i, labels[start]))
            start = i
    return out


def timeline_panel(ax, tl: Timeline, *, at_t: float | None = None, distance: bool = True) -> None:
    """Draw ``tl`` on ``ax``: T^L, T and β (left axis, 0-1), the behaviour as coloured bands
    behind them, the distance to the target on a right axis (m; gaps where there is none) when
    ``distance`` — to the measured target (solid, :attr:`Timeline.distance_label`) and to the
    forecast the tree acts on (dotted, :attr:`Timeline.forecast_label`) where known — and a
    vertical line at ``at_t`` s."""
    from matplotlib.patches import Patch

    t = tl.t_s
    if not len(t):
        ax.text(0.5, 0.5, "no ticks", ha="center", va="center", transform=ax.transAxes)
        return
    dt = float(np.median(np.diff(t))) if len(t) > 1 else CONTROL_PERIOD_S
    edges = np.append(t, t[-1] + dt)
    bands = []
    for a, b, name in _runs(tl.behaviour):
        ax.axvspan(edges[a], edges[b], color=_hex(behaviour_rgb(name)), alpha=0.22, lw=0, zorder=0)
        if name not in bands:
            bands.append(name)
    lines = [ax.plot(t, tl.threat_lidar, color="#d62728", lw=1.4, label="T^L (LiDAR max)")[0],
             ax.plot(t, tl.threat, color="#ff7f0e", lw=1.8, label="T (target)")[0],
             ax.plot(t, tl.beta, color="#1f77b4", lw=1.4, ls="--", label="β")[0]]
    top = float(np.nanmax(np.concatenate([tl.threat_lidar, tl.threat, tl.beta])))
    if top > 2.0:  # threats are unbounded (Eq. 1 grows as the TTC shrinks): 0-1 stays linear, above is log
        ax.set_yscale("symlog", linthresh=1.0, linscale=2.0)
        ax.set_ylim(-0.02, top * 1.3)
    else:
        ax.set_ylim(-0.02, max(1.05, 1.05 * top))
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("t [s] (robot clock)")
    ax.set_ylabel("T^L, T, β")
    ax.grid(True, alpha=0.3)
    far = tl.distance_forecast_m
    far = far if far is not None and len(far) == len(t) and np.isfinite(far).any() else None
    if distance and np.isfinite(tl.distance_m).any():
        ax2 = ax.twinx()
        lines.append(ax2.plot(t, tl.distance_m, color="#2ca02c", lw=1.6, ls="-", label=tl.distance_label)[0])
        top = float(np.nanmax(tl.distance_m))
        if far is not None:  # the forecast the tree acts on: ~0 m while a ball is still a metre out
            lines.append(ax2.plot(t, far, color="#00a0d0", lw=1.2, ls=":", label=tl.forecast_label)[0])
            top = max(top, float(np.nanmax(far)))
        ax2.set_ylabel("distance [m]")
        ax2.set_ylim(0.0, top * 1.1 + 0.1)
    if at_t is not None:
        ax.axvline(at_t, color="black", lw=1.2, zorder=5)
    handles = lines + [Patch(color=_hex(behaviour_rgb(b)), alpha=0.35, label=b) for b in bands]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.07 if distance else 1.01, 1.0), fontsize=7,
              frameon=False)


def highest_threat_index(ticks: list[dict]) -> int:
    """The tick with the highest T (then T^L): the default moment of the picture (0 when empty)."""
    if not ticks:
        return 0
    vals = [threat_of(r) for r in ticks]
    return max(range(len(ticks)), key=lambda i: (vals[i][1], vals[i][0], -i))


def index_at_time(ticks: list[dict], t_s: float) -> int:
    """The last tick at or before ``t_s`` (s; the first tick when earlier than all)."""
    times = np.array([r["t"] for r in ticks], dtype=float)
    return max(0, int(np.searchsorted(times, float(t_s) + 1e-9, side="right")) - 1)


def _body_outline(p, yaw: float) -> np.ndarray:
    hx, hy = BODY_HALF_M
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    c, s = math.cos(yaw), math.sin(yaw)
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(p[:2], dtype=float)


def _draw_map(ax, ticks: list[dict], at: int, cloud_w, robot_radius_m: float) -> None:
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon, Rectangle

    rec = ticks[at]
    robot = rec.get("robot")
    centre = np.asarray(robot["p"][:2], dtype=float) if robot else np.zeros(2)
    half = MIN_HALF_M
    tracks = merged_tracks(rec)
    for tr in tracks:
        d = float(np.hypot(*(np.asarray(tr["p"][:2]) - centre)))
        if d <= FOCUS_M:
            half = max(half, d + float(tr["r"]) + 0.5)
    if cloud_w is not None and len(cloud_w):
        pts = np.asarray(cloud_w, dtype=float).reshape(-1, 3)
        if len(pts) > MAX_CLOUD:
            pts = pts[np.random.default_rng(0).choice(len(pts), MAX_CLOUD, replace=False)]
        ax.scatter(pts[:, 0], pts[:, 1], s=1.0, c=height_rgb(pts[:, 2]) / 255.0, lw=0, zorder=1,
                   label="LiDAR frame (colour: height)")
    cl = rec.get("clusters")
    if cl is not None:
        for i, (lo, hi) in enumerate(zip(cl["min"], cl["max"])):
            ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, ec="0.35", lw=0.8,
                                   ls="--", zorder=2, label="LiDAR clusters" if i == 0 else None))
    # the path so far, coloured by behaviour
    path = [(r["robot"]["p"][:2], (r.get("decision") or {}).get("behaviour", "")) for r in ticks[:at + 1] if r.get("robot")]
    if len(path) > 1:
        xy = np.array([p for p, _ in path], dtype=float)
        segs = np.stack([xy[:-1], xy[1:]], axis=1)
        ax.add_collection(LineCollection(segs, colors=[_hex(behaviour_rgb(b)) for _, b in path[:-1]], lw=2.5, zorder=3))
    if robot:
        yaw = float(robot["yaw"])
        ax.add_patch(Polygon(_body_outline(robot["p"], yaw), closed=True, fc="#5a5ac8", ec="black", alpha=0.8,
                             zorder=4, label="robot"))
        ax.add_patch(Circle(centre, robot_radius_m, fill=False, ec="#5a5ac8", ls=":", lw=1.0, zorder=4))
        ax.annotate("", xy=centre + 0.6 * np.array([math.cos(yaw), math.sin(yaw)]), xytext=centre,
                    arrowprops=dict(arrowstyle="-|>", color="black", lw=1.2), zorder=5)
    for tr in tracks:
        p, v, r = np.asarray(tr["p"], dtype=float), np.asarray(tr["v"], dtype=float), max(float(tr["r"]), 0.05)
        colour = _hex(threat_rgb(tr["threat"]))
        ax.add_patch(Circle(p[:2], r, fc=colour, ec="black", lw=0.8, alpha=0.85, zorder=6))
        if np.hypot(v[0], v[1]) > 1e-3:
            ax.annotate("", xy=p[:2] + ARROW_S * v[:2], xytext=p[:2],
                        arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.6), zorder=6)
        threat = "T=?" if tr["threat"] is None else f"T={tr['threat']:.2f}"
        ax.text(p[0] + r + 0.08, p[1] + r + 0.08, f"#{tr['id']} {threat}" + (f"\n{tr['label']}" if tr.get("label") else ""),
                fontsize=7, zorder=7, bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.6", alpha=0.8))
    tgt = rec.get("target")
    layers = target_layers(tgt)
    for item in layers:  # the target as measured (magenta), the forecast the tree acts on (cyan, dashed)
        forecast = item["kind"] == "forecast"
        p = np.asarray(item["p"], dtype=float)
        d = "" if item["distance_m"] is None else f", {item['distance_m']:.2f} m"
        ax.add_patch(Circle(p[:2], 1.4 * max(float(item["r"]), 0.05) + (0.05 if forecast else 0.1), fill=False,
                            ec=_hex(item["rgb"]), lw=1.6 if forecast else 2.2, ls="--" if forecast else "-", zorder=7,
                            label=f"#{tgt['id']} {item['label']}{d}"))
        if forecast:
            q = np.asarray(layers[0]["p"], dtype=float)
            ax.plot([q[0], p[0]], [q[1], p[1]], color=_hex(item["rgb"]), lw=1.0, ls=":", zorder=7)
    world_axes(ax, centre, half)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85, markerscale=6)


def _draw_camera(ax, rec: dict, rgb, mask) -> None:
    from matplotlib.patches import Rectangle

    ax.set_xticks([])
    ax.set_yticks([])
    if rgb is None:
        ax.text(0.5, 0.5, "no camera image", ha="center", va="center", transform=ax.transAxes)
        ax.set_title("camera")
        return
    img = np.asarray(rgb, dtype=np.uint8)
    ax.imshow(img, interpolation="nearest")
    if mask is not None and np.any(mask):
        m = np.asarray(mask)
        over = np.zeros(m.shape + (4,), dtype=float)
        for tid in np.unique(m[m > 0]):
            over[m == tid] = (*_hex(_id_rgb(int(tid))), 0.5)
        ax.imshow(over, interpolation="nearest")
    for b in rec.get("camera") or []:
        x0, y0, x1, y1 = b["xyxy"]
        colour = _hex(_id_rgb(int(b["track_id"])))
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec=colour, lw=1.8))
        inside = y0 < 14  # a box at the top edge gets its label inside
        ax.text(x0 + (2 if inside else 0), y0 + 2 if inside else y0 - 2, f"{b['label']} #{b['track_id']} {b['score']:.2f}",
                color="white", fontsize=7, va="top" if inside else "bottom",
                bbox=dict(boxstyle="square,pad=0.15", fc=colour, ec="none", alpha=0.85))
    ax.set_xlim(-0.5, img.shape[1] - 0.5)
    ax.set_ylim(img.shape[0] - 0.5, -0.5)
    ax.set_title(f"camera at t = {rec['t']:.2f} s: tracked boxes and depth masks", fontsize=9)


_ID_RGB = ((255, 127, 14), (23, 190, 207), (227, 119, 194), (188, 189, 34), (44, 160, 44), (214, 39, 40),
           (148, 103, 189), (140, 86, 75), (31, 119, 180))


def _id_rgb(track_id: int) -> tuple[int, int, int]:
    return _ID_RGB[(track_id - 1) % len(_ID_RGB)]


def plot_view(path, ticks: list[dict], at_index: int, cloud_w: np.ndarray | None = None, rgb: np.ndarray | None = None,
              mask: np.ndarray | None = None, title: str = "", robot_radius_m: float = 0.35) -> Path:
    """Write the live view's picture of tick ``at_index`` of ``ticks`` (tick JSON objects) to
    ``path`` (PNG; parent folders made); returns the path. Drawn: a top-down map (the LiDAR
    frame ``cloud_w`` (N, 3) m in W coloured by height, the clusters' boxes, each track as its
    radius coloured by threat with ``#id T=…`` and a velocity arrow (0.5 s ahead), the target
    ringed as measured at the tick (magenta, ``target measured (camera|lidar)``) and as the
    forecast the tree acts on (cyan, dashed, ``forecast +0.37 s``), the robot's body, safety radius
    and path so far coloured by behaviour), the camera
    image ``rgb`` with the tracked boxes and the depth masks ``mask`` (label image) over it, and
    the timeline of T^L, T, β, the distances to the measured target and to its forecast and the
    behaviour, with a line at the tick."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not ticks:
        raise ValueError("plot_view: no ticks to draw")
    if not 0 <= at_index < len(ticks):
        raise ValueError(f"plot_view: at_index {at_index} is outside the {len(ticks)} ticks")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = ticks[at_index]
    fig = Figure(figsize=(13.0, 9.0), dpi=110)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, height_ratios=(3.0, 1.25), width_ratios=(1.0, 1.15), hspace=0.28, wspace=0.12)
    _draw_map(fig.add_subplot(grid[0, 0]), ticks, at_index, cloud_w, robot_radius_m)
    # the image is the newest at or before the tick: its boxes are those of the tick that processed it
    cam_rec = next((ticks[i] for i in range(at_index, -1, -1) if ticks[i].get("camera") is not None), rec)
    _draw_camera(fig.add_subplot(grid[0, 1]), cam_rec, rgb, mask)
    ax_t = fig.add_subplot(grid[1, :])
    timeline_panel(ax_t, Timeline.from_records(ticks), at_t=float(rec["t"]))
    d = rec.get("decision") or {}
    tl, th, beta = threat_of(rec)
    tgt = "none" if d.get("target_id") is None else f"#{d['target_id']}"
    head = f"t = {rec['t']:.2f} s   behaviour {d.get('behaviour', '?')}   target {tgt}   T^L = {tl:.2f}   T = {th:.2f}   β = {beta:.2f}"
    fig.suptitle(f"{title}\n{head}" if title else head, fontsize=11)
    fig.savefig(path, format="png", bbox_inches="tight")
    fig.clear()
    return path
