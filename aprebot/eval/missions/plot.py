"""Top-down plot of one trial (x right, y up, world frame, metres) as a PNG.

matplotlib is imported lazily and drawn through its Agg canvas on a bare ``Figure`` (no
pyplot, no global backend switch), so it needs no display and leaves an interactive
session's backend alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from aprebot.eval.missions.metrics import TrialRecord, closest_approach

__all__ = ["BEHAVIOUR_COLOURS", "plot_trajectory"]

#: Colour of the robot's path per dominant behaviour.
BEHAVIOUR_COLOURS = {
    "scan": "#7f7f7f",
    "track": "#1f77b4",
    "reorient": "#ff7f0e",
    "retreat": "#2ca02c",
    "reflex": "#9467bd",
}
_EXTRA_COLOURS = ("#8c564b", "#e377c2", "#bcbd22", "#17becf")
_OBSTACLE_COLOURS = ("#d62728", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
HEADING_PERIOD_S = 0.5


#: Obstacle positions farther than this (m) from every robot position do not widen the plot.
FOCUS_M = 6.0


def plot_trajectory(path_png: str | Path, rec: TrialRecord, title: str = "", timeline=None) -> Path:
    """Write a top-down PNG of ``rec`` to ``path_png`` (parent folders created); returns the path.

    Drawn: the robot's base path coloured by behaviour (legend), heading arrows every ~0.5 s,
    the robot's footprint at the start, each dynamic obstacle's path (its closest core point;
    the primary one thicker), static clutter as its footprint circle, the closest approach to a
    dynamic obstacle with its d_min annotation, contact ticks as red crosses and the first
    fallen tick. With ``timeline`` (:class:`aprebot.eval.missions.view_plot.Timeline`, e.g.
    ``Timeline.from_log(log.t_s, log.decisions, log.targets)``) a panel under the map shows
    T^L, T, β, the distance to the target as measured at each tick (and, dotted, to the forecast
    the tree acts on, ``prediction.latency_s`` ahead, where the log holds both) and the behaviour
    as coloured bands over time, with the closest approach's time marked.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    path_png = Path(path_png)
    path_png.parent.mkdir(parents=True, exist_ok=True)
    xy = rec.robot_p[:, :2]
    t = rec.t_s
    fig = Figure(figsize=(7.5, 7.0 if timeline is None else 9.6), dpi=120)
    FigureCanvasAgg(fig)
    if timeline is None:
        ax = fig.add_subplot(1, 1, 1)
    else:
        grid = fig.add_gridspec(2, 1, height_ratios=(7.0, 2.2), hspace=0.22)
        ax = fig.add_subplot(grid[0])
    handles: list = []

    # Robot path, one segment per control period, coloured by the behaviour of its start tick.
    colours = dict(BEHAVIOUR_COLOURS)
    for b in rec.behaviour:
        if b not in colours:
            colours[b] = _EXTRA_COLOURS[(len(colours) - len(BEHAVIOUR_COLOURS)) % len(_EXTRA_COLOURS)]
    if rec.n_ticks > 1:
        segs = np.stack([xy[:-1], xy[1:]], axis=1)
        seg_c = [colours[b] for b in rec.behaviour[:-1]]
        ax.add_collection(LineCollection(segs, colors=seg_c, linewidths=2.5, zorder=3))
    for b in dict.fromkeys(rec.behaviour):
        handles.append(Line2D([], [], color=colours[b], lw=2.5, label=f"robot: {b}"))

    # Extent first (so arrow length and padding scale with the scene).
    # The window holds the robot's path and the obstacles' within FOCUS_M of it: a person who walks
    # on for 10 m after passing would otherwise shrink the robot to a dot (their path is clipped).
    pts = [xy]
    if rec.n_obstacles:
        obs = rec.obstacle_closest[:, :, :2].reshape(-1, 2)
        probe = xy[:: max(1, len(xy) // 50)]
        near = np.min(np.linalg.norm(obs[:, None, :] - probe[None, :, :], axis=2), axis=1) <= FOCUS_M
        pts.append(obs[near])
    allp = np.concatenate(pts, axis=0)
    span = float(max(np.ptp(allp[:, 0]), np.ptp(allp[:, 1]), 1.0))
    arrow = max(0.1, 0.05 * span)

    # Heading arrows every ~HEADING_PERIOD_S.
    marks = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, HEADING_PERIOD_S)))
    marks = marks[marks < rec.n_ticks]
    yaw = rec.robot_yaw[marks]
    ax.quiver(xy[marks, 0], xy[marks, 1], arrow * np.cos(yaw), arrow * np.sin(yaw), angles="xy",
              scale_units="xy", scale=1.0, width=0.004, color="black", alpha=0.7, zorder=4)
    handles.append(Line2D([], [], color="black", marker=r"$\rightarrow$", ls="", ms=10,
                          label=f"heading (every {HEADING_PERIOD_S:g} s)"))

    # Start, with the robot's footprint.
    ax.add_patch(Circle(xy[0], rec.robot_radius_m, fill=False, ls="--", ec="black", lw=1.0, zorder=3))
    ax.plot(*xy[0], marker="o", ms=8, mfc="white", mec="black", ls="", zorder=5)
    handles.append(Line2D([], [], marker="o", ms=8, mfc="white", mec="black", ls="", label="start"))

    # Obstacles.
    static_drawn = False
    for j in range(rec.n_obstacles):
        oxy = rec.obstacle_closest[:, j, :2]
        r = float(rec.obstacle_radius_m[j])
        if not rec.obstacle_dynamic[j]:
            ax.add_patch(Circle(oxy[0], max(r, 0.02), fc="#bbbbbb", ec="#555555", hatch="//",
                                alpha=0.8, zorder=2))
            if not static_drawn:
                handles.append(Circle((0, 0), 1, fc="#bbbbbb", ec="#555555", hatch="//", label="static clutter"))
                static_drawn = True
            continue
        c = _OBSTACLE_COLOURS[j % len(_OBSTACLE_COLOURS)]
        primary = j == rec.primary
        ax.plot(oxy[:, 0], oxy[:, 1], color=c, lw=2.0 if primary else 1.2, ls="-" if primary else "--", zorder=2)
        ax.plot(*oxy[0], marker="s", ms=6, color=c, ls="", zorder=5)
        if len(oxy) > 1 and np.linalg.norm(oxy[-1] - oxy[-2]) > 1e-9:
            ax.annotate("", xy=oxy[-1], xytext=oxy[-2],
                        arrowprops=dict(arrowstyle="-|>", color=c, lw=1.2), zorder=5)
        tag = "primary obstacle" if primary else f"obstacle {j}"
        handles.append(Line2D([], [], color=c, lw=2.0 if primary else 1.2, ls="-" if primary else "--",
                              marker="s", ms=5, label=f"{tag} (r = {r:.2f} m)"))

    # Closest approach over dynamic obstacles.
    ca = closest_approach(rec)
    if ca is not None:
        k, j, d = ca
        o = rec.obstacle_closest[k, j, :2]
        ax.plot([xy[k, 0], o[0]], [xy[k, 1], o[1]], color="black", ls=":", lw=1.2, zorder=4)
        ax.add_patch(Circle(xy[k], rec.robot_radius_m, fill=False, ec="black", ls=":", lw=1.0, zorder=3))
        ax.add_patch(Circle(o, float(rec.obstacle_radius_m[j]), fill=False, ec="black", ls=":", lw=1.0, zorder=3))
        ax.plot(*xy[k], marker="*", ms=14, color="gold", mec="black", ls="", zorder=6)
        ax.annotate(f"d_min = {d:.2f} m\nt = {t[k]:.2f} s", xy=xy[k], xytext=(12, 12),
                    textcoords="offset points", fontsize=9, zorder=7,
                    bbox=dict(boxstyle="round", fc="white", ec="0.5", alpha=0.9))
        handles.append(Line2D([], [], marker="*", ms=12, color="gold", mec="black", ls="", label="closest approach"))

    # Contacts and fall.
    hit = np.flatnonzero(np.any(rec.contact, axis=1)) if rec.n_obstacles else np.zeros(0, dtype=int)
    if hit.size:
        ax.plot(xy[hit, 0], xy[hit, 1], marker="x", ms=9, mew=2.0, color="red", ls="", zorder=7)
        handles.append(Line2D([], [], marker="x", ms=9, mew=2.0, color="red", ls="", label="contact"))
    fall = np.flatnonzero(rec.fallen)
    if fall.size:
        ax.plot(*xy[fall[0]], marker="v", ms=10, color="black", ls="", zorder=7)
        handles.append(Line2D([], [], marker="v", ms=10, color="black", ls="",
                              label=f"fallen (t = {t[fall[0]]:.2f} s)"))

    # A square window around everything drawn, so equal axes need no further adjustment.
    mid = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.5 * span + 0.1 * span + max(rec.robot_radius_m, float(rec.obstacle_radius_m.max(initial=0.0)))
    from aprebot.eval.missions.view_plot import world_axes

    world_axes(ax, mid, half)
    head = title
    if not head:
        head = (rec.scenario or "trial") + (f"  seed {rec.seed}" if rec.seed is not None else "")
        head += f"  ({rec.direction})" if rec.direction else ""
    ax.set_title(head)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, frameon=False)
    if timeline is not None:
        from aprebot.eval.missions.view_plot import timeline_panel

        timeline_panel(fig.add_subplot(grid[1]), timeline, at_t=None if ca is None else float(t[ca[0]]))
    fig.savefig(path_png, format="png", bbox_inches="tight")
    fig.clear()
    return path_png
