"""The figures of ``aprebot paper`` (the paper's Figs. 4-5 in the simulator) as PNGs.

- ``fig_direction_asr.png``: ASR per approach direction on polar axes (robot body frame, front
  up, left to the left), one line per row: Table I's methods beside Table II's ablations.
- ``fig_tnl.png``, ``fig_dmin.png``: the distribution of TNL and of d_min (m) over the
  successful trials of each row, as box plots with every trial drawn as a point.

matplotlib is imported lazily and drawn through its Agg canvas on a bare ``Figure`` (no pyplot,
no global backend switch), as :mod:`aprebot.eval.missions.plot` does. Rows without data are left out;
a figure with nothing to draw is not written.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from aprebot.eval.missions.metrics import DIRECTIONS

__all__ = ["DIRECTION_ANGLE_RAD", "plot_direction_asr", "plot_distributions", "write_figures"]

#: Where each approach direction sits on the polar plot: body-frame azimuth of the approach (rad,
#: counter-clockwise from the front).
DIRECTION_ANGLE_RAD = {"front": 0.0, "left": 0.5 * math.pi, "rear": math.pi, "right": 1.5 * math.pi}
_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")
_STYLES = ("-", "--", "-.", ":")  # lines that coincide stay told apart
_JITTER_SEED = 7  # the points' horizontal jitter is the same on every run


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=120)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", bbox_inches="tight")
    fig.clear()
    return path


def plot_direction_asr(path: str | Path, panels: list[tuple[str, dict[str, dict[str, float]]]]) -> Path | None:
    """ASR (%) per approach direction, one polar axis per panel ``(title, {label: {direction:
    asr in [0, 1]}})`` with a closed line per label; None (nothing written) when no panel has a
    direction of :data:`DIRECTION_ANGLE_RAD`."""
    panels = [(t, {k: v for k, v in rows.items() if any(d in DIRECTION_ANGLE_RAD for d in v)}) for t, rows in panels]
    panels = [(t, rows) for t, rows in panels if rows]
    if not panels:
        return None
    fig = _figure(5.5 * len(panels), 5.2)
    for i, (title, rows) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1, projection="polar")
        ax.set_theta_zero_location("N")  # front up
        ax.set_theta_direction(1)  # counter-clockwise: left on the left
        for j, (label, by_dir) in enumerate(rows.items()):
            dirs = [d for d in DIRECTIONS if d in by_dir and d in DIRECTION_ANGLE_RAD]
            theta = [DIRECTION_ANGLE_RAD[d] for d in dirs]
            r = [100.0 * by_dir[d] for d in dirs]
            if len(dirs) > 2:  # a polygon round the robot
                theta, r = theta + theta[:1], r + r[:1]
            c = _COLOURS[j % len(_COLOURS)]
            ax.plot(theta, r, color=c, lw=1.8, ls=_STYLES[j % len(_STYLES)], marker="o", ms=4, label=label)
            ax.fill(theta, r, color=c, alpha=0.06)
        ax.set_xticks([DIRECTION_ANGLE_RAD[d] for d in ("front", "left", "rear", "right")])
        ax.set_xticklabels(["front", "left", "rear", "right"])
        ax.set_ylim(0.0, 100.0)
        ax.set_yticks([25, 50, 75, 100])
        ax.set_yticklabels(["25 %", "50 %", "75 %", "100 %"], fontsize=7)
        ax.set_title(title, pad=18)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.08), fontsize=8, frameon=False, ncol=2)
    return _save(fig, Path(path))


def plot_distributions(path: str | Path, quantity: str,
                       panels: list[tuple[str, dict[str, list[float]]]]) -> Path | None:
    """Box plots of ``quantity`` (its axis label), one axis per panel ``(title, {label:
    values})``, every value also drawn as a jittered point; labels without values are left out;
    None (nothing written) when no panel has any."""
    panels = [(t, {k: list(v) for k, v in rows.items() if len(v)}) for t, rows in panels]
    panels = [(t, rows) for t, rows in panels if rows]
    if not panels:
        return None
    rng = np.random.default_rng(_JITTER_SEED)
    fig = _figure(max(4.5, 1.3 * sum(len(r) for _, r in panels) + 1.5 * len(panels)), 4.5)
    for i, (title, rows) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        data = [np.asarray(v, dtype=float) for v in rows.values()]
        ax.boxplot(data, showfliers=False, widths=0.55, medianprops={"color": "black"})
        for j, v in enumerate(data):
            x = j + 1 + rng.uniform(-0.16, 0.16, size=v.size)
            ax.plot(x, v, ls="", marker="o", ms=3.5, alpha=0.55, color=_COLOURS[j % len(_COLOURS)])
        ax.set_xticks(range(1, len(data) + 1))
        ax.set_xticklabels([f"{k}\n(n={len(v)})" for k, v in rows.items()], fontsize=8)
        ax.set_ylabel(quantity)
        ax.set_title(title)
        ax.grid(True, axis="y", alpha=0.3)
    return _save(fig, Path(path))


def write_figures(out_dir: str | Path, table1: dict, table2: dict,
                  values: dict[str, dict[str, list[float]]]) -> list[Path]:
    """The three figures of the tables' rows into ``out_dir``: ``table1``/``table2`` are the
    rows' JSON entries (``asr_by_direction``, ``status``), ``values[key][row]`` the per-trial
    values of ``tnl`` and ``d_min_m`` over successful trials. Returns the paths written."""
    out = Path(out_dir)

    def ok(entries: dict) -> dict:
        return {n: e for n, e in entries.items() if e.get("status") == "ok"}

    def directions(entries: dict) -> dict:
        return {n: {d: s["asr"] for d, s in (e.get("asr_by_direction") or {}).items() if s.get("asr") is not None}
                for n, e in ok(entries).items()}

    def dist(key: str, entries: dict) -> dict:
        return {n: values.get(key, {}).get(n, []) for n in ok(entries)}

    written = [
        plot_direction_asr(out / "fig_direction_asr.png", [("Table I: ASR per approach direction", directions(table1)),
                                                           ("Table II: ablations", directions(table2))]),
        plot_distributions(out / "fig_tnl.png", "TNL (successful trials)",
                           [("Table I: methods", dist("tnl", table1)), ("Table II: ablations", dist("tnl", table2))]),
        plot_distributions(out / "fig_dmin.png", "d_min [m] (successful trials)",
                           [("Table I: methods", dist("d_min_m", table1)),
                            ("Table II: ablations", dist("d_min_m", table2))]),
    ]
    return [p for p in written if p is not None]
