"""The live view's offline picture: map, camera and timeline from tick JSON objects, without a display."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from aprebot.eval.missions.view_plot import Timeline, highest_threat_index, index_at_time, plot_view  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def tick_dicts(n=40, dt=0.05) -> list[dict]:
    """Tick objects (describe_tick's layout) of a robot backing away from a ball (id 7) that
    flies in from +x, with a person (id 3) beside; the camera has the ball from tick 10."""
    out = []
    for k in range(n):
        t = k * dt
        robot_p = [-0.3 * max(0.0, t - 1.0), 0.0, 0.3]
        ball = [3.0 - 2.5 * t, 0.2, 0.4 + 0.3 * t]
        threat = min(1.0, 0.03 * k)
        behaviour = "scan" if k < 10 else "track" if k < 25 else "retreat"
        target = None if k < 10 else {"id": 7, "source": "camera", "p": ball, "v": [-2.5, 0, 0.3], "r": 0.11,
                                      "distance_m": float(np.hypot(ball[0] - robot_p[0], ball[1]))}
        tracks = [{"id": 3, "source": "lidar", "p": [1.0, 1.5, 0.9], "v": [0.0, -0.6, 0.0], "r": 0.3, "label": "",
                   "threat": 0.1, "ttc_s": 4.0},
                  {"id": 7, "source": "lidar", "p": ball, "v": [-2.5, 0, 0.3], "r": 0.11, "label": "",
                   "threat": threat, "ttc_s": 1.0}]
        if k >= 10:
            tracks.append({"id": 7, "source": "camera", "p": ball, "v": [-2.5, 0, 0.3], "r": 0.11, "label": "ball",
                           "threat": threat, "ttc_s": 1.0})
        out.append({
            "t": t, "stamps": {"odom": t, "lidar": t if k % 2 == 0 else None, "rgbd": None},
            "skill_before": False, "skill_after": False, "skill": None,
            "robot": {"p": robot_p, "v": [0, 0, 0], "yaw": 0.05 * k},
            "decision": {"t": t, "behaviour": behaviour, "target_id": None if target is None else 7,
                         "threat_lidar": threat, "threat": threat if target else 0.0, "beta": 0.6 if k >= 25 else 0.0,
                         "yaw_rate": 0.0, "v_cmd": [0.0, 0.0]},
            "command": [0.0, 0.0, 0.0], "target": target, "tracks": tracks,
            "clusters": {"center": [ball], "min": [[b - 0.1 for b in ball]], "max": [[b + 0.1 for b in ball]],
                         "n_points": [14]} if k % 2 == 0 else None,
            "camera": [{"track_id": 7, "xyxy": [30.0, 10.0, 44.0, 24.0], "label": "ball", "score": 0.91,
                        "mask_px": 100}] if k >= 10 else None,
            "tree": None,
        })
    return out


def test_plot_view_writes_a_png_without_a_display(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("MPLBACKEND", raising=False)
    ticks = tick_dicts()
    at = highest_threat_index(ticks)
    assert ticks[at]["decision"]["threat"] == max(r["decision"]["threat"] for r in ticks)
    cloud = np.random.default_rng(0).uniform([-3, -3, 0], [3, 3, 1.5], size=(30000, 3))
    rgb = np.full((48, 64, 3), 90, np.uint8)
    mask = np.zeros((48, 64), np.uint16)
    mask[12:22, 32:42] = 7
    out = plot_view(tmp_path / "sub" / "view.png", ticks, at, cloud, rgb, mask, title="synthetic")
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 50_000
    if "matplotlib.pyplot" in sys.modules:
        import matplotlib.pyplot as plt

        assert plt.get_fignums() == []


def test_plot_view_without_sensors_and_bad_index(tmp_path):
    ticks = tick_dicts(3)
    assert plot_view(tmp_path / "bare.png", ticks, 0).read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(ValueError, match="at_index 5 is outside the 3 ticks"):
        plot_view(tmp_path / "x.png", ticks, 5)
    with pytest.raises(ValueError, match="no ticks"):
        plot_view(tmp_path / "x.png", [], 0)


def test_timeline_from_records_and_times():
    ticks = tick_dicts()
    tl = Timeline.from_records(ticks)
    assert len(tl.t_s) == 40 and tl.behaviour[0] == "scan" and tl.behaviour[-1] == "retreat"
    assert np.isnan(tl.distance_m[0]) and np.isfinite(tl.distance_m[10])
    assert tl.beta[30] == pytest.approx(0.6)
    assert index_at_time(ticks, 0.52) == 10
    assert index_at_time(ticks, -1.0) == 0 and index_at_time(ticks, 99.0) == 39


def _engagement_records():
    """Tick objects of the scripted engagement (tests/engagement.py) as a recording holding the
    measured state has them, and as an older one without it."""
    from engagement import engagement_ticks
    from aprebot.record.tick import describe_tick
    from aprebot.view import tick_target

    new = [{**describe_tick(t), "target": tick_target(t)} for t in engagement_ticks()]
    old = [{**r, "target": {k: r["target"][k] for k in ("id", "source", "p", "v", "r", "distance_m")}} for r in new]
    return new, old


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_the_timeline_plots_the_measured_distance_beside_the_forecast():
    """A ball 1 m out at 5 m/s: the distance to the target is the measured ~1.0 m; the forecast
    the tree acts on (0.37 s ahead, stopped at the closest approach) is a second line at ~0.1 m."""
    from matplotlib.figure import Figure

    from engagement import FORECAST_M, MEASURED_M
    from aprebot.eval.missions.view_plot import timeline_panel

    new, old = _engagement_records()
    tl = Timeline.from_records(new)
    assert tl.distance_kind == "measured" and tl.horizon_s == pytest.approx(0.37)
    assert tl.distance_m[-1] == pytest.approx(MEASURED_M, abs=0.01)
    assert tl.distance_forecast_m[-1] == pytest.approx(FORECAST_M, abs=0.01)
    assert tl.distance_m[-1] - tl.distance_forecast_m[-1] > 0.8
    ax = Figure().add_subplot(1, 1, 1)
    timeline_panel(ax, tl)
    assert {"distance to target, measured [m]", "distance to forecast +0.37 s [m]"} <= set(_legend(ax))
    before = Timeline.from_records(old)  # a recording without the measured state: one line, no claim
    assert before.distance_kind == "target" and np.isnan(before.distance_forecast_m).all()
    assert before.distance_m[-1] == pytest.approx(FORECAST_M, abs=0.01)
    ax = Figure().add_subplot(1, 1, 1)
    timeline_panel(ax, before)
    labels = _legend(ax)
    assert "distance to target [m]" in labels and not any("forecast" in x or "measured" in x for x in labels)


def test_the_picture_rings_the_measured_target_and_its_forecast(tmp_path, monkeypatch):
    """The map's legend names both rings with their distances; an older recording's one ring
    is ``target (camera)``."""
    from aprebot.eval.missions import view_plot

    new, old = _engagement_records()
    legends = []
    real = view_plot._draw_map

    def keep(ax, *args):  # the map's legend, read before the figure is cleared
        real(ax, *args)
        legends.append(_legend(ax))

    monkeypatch.setattr(view_plot, "_draw_map", keep)
    assert plot_view(tmp_path / "e.png", new, len(new) - 1).read_bytes()[:8] == PNG_MAGIC
    assert {"#7 target measured (camera), 1.00 m", "#7 forecast +0.37 s, 0.10 m"} <= set(legends[-1])
    plot_view(tmp_path / "old.png", old, len(old) - 1)
    assert "#7 target (camera), 0.10 m" in legends[-1] and not any("forecast" in x for x in legends[-1])
