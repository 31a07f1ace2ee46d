"""The trial plot writes a PNG without a display."""

from __future__ import annotations

import sys

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from aprebot.eval.missions.metrics import TrialRecord  # noqa: E402
from aprebot.eval.missions.plot import plot_trajectory  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def small_record(n_obstacles=2) -> TrialRecord:
    k = 31
    t = np.arange(k) * 0.1
    robot_p = np.stack([np.zeros(k), -0.3 * np.clip(t - 1.0, 0, None), np.full(k, 0.3)], 1)
    robot_v = np.gradient(robot_p, t, axis=0)
    ball = np.stack([3.0 - 2.0 * t, np.full(k, 0.2), np.full(k, 0.3)], 1)
    box = np.tile([1.0, 1.0, 0.3], (k, 1))
    closest = np.stack([ball, box], 1)[:, :n_obstacles]
    vel = np.zeros_like(closest)
    vel[:, :1, 0] = -2.0
    contact = np.zeros((k, n_obstacles), bool)
    contact[15, :1] = True
    behaviour = ["scan"] * 8 + ["reorient"] * 4 + ["retreat"] * 6 + ["reflex"] * 5 + ["track"] * 8
    return TrialRecord(
        t_s=t, robot_p=robot_p, robot_v=robot_v, robot_yaw=np.linspace(0.0, np.pi, k),
        obstacle_closest=closest, obstacle_v=vel,
        obstacle_radius_m=[0.11, 0.25][:n_obstacles], obstacle_dynamic=[True, False][:n_obstacles],
        contact=contact, fallen=np.arange(k) >= 28, energy_increment_j=np.ones(k), behaviour=behaviour,
        robot_radius_m=0.3, primary=0 if n_obstacles else None, direction="front",
        scenario="front_ball", seed=3,
    )


def test_writes_a_png_without_a_display(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("MPLBACKEND", raising=False)
    out = plot_trajectory(tmp_path / "sub" / "trial.png", small_record(), title="front ball, seed 3")
    data = out.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 10_000
    if "matplotlib.pyplot" in sys.modules:  # the plot itself never registers pyplot figures
        import matplotlib.pyplot as plt

        assert plt.get_fignums() == []


@pytest.mark.parametrize("n_obstacles", [0, 1])
def test_few_obstacles_and_one_tick(tmp_path, n_obstacles):
    out = plot_trajectory(tmp_path / f"trial{n_obstacles}.png", small_record(n_obstacles))
    assert out.read_bytes()[:8] == PNG_MAGIC
    one = TrialRecord(
        t_s=[0.0], robot_p=[[0.0, 0.0, 0.3]], robot_v=[[0.0, 0.0, 0.0]], robot_yaw=[0.0],
        obstacle_closest=np.zeros((1, 0, 3)), obstacle_v=np.zeros((1, 0, 3)), obstacle_radius_m=[],
        obstacle_dynamic=[], contact=np.zeros((1, 0), bool), fallen=[False], energy_increment_j=[0.0],
        behaviour=["scan"], robot_radius_m=0.3, primary=None, direction="", scenario="", seed=None,
    )
    assert plot_trajectory(tmp_path / "one.png", one).read_bytes()[:8] == PNG_MAGIC


def test_timeline_panel_under_the_map(tmp_path):
    from aprebot.core.messages import Decision
    from aprebot.eval.missions.view_plot import Timeline
    from aprebot.robot.mission import TargetView

    rec = small_record()
    decisions, targets = [], []
    for k, (t, b) in enumerate(zip(rec.t_s, rec.behaviour)):
        engaged = b != "scan"
        threat = min(1.0, 0.04 * k)
        decisions.append(Decision(float(t), b, 1 if engaged else None, threat, threat if engaged else 0.0,
                                  0.5 if b == "retreat" else 0.0, 0.0, np.zeros(2)))
        ball = rec.obstacle_closest[k, 0]
        targets.append(TargetView(1, ball, np.array([-2.0, 0, 0]), 0.11, "camera",
                                  float(np.hypot(*(ball[:2] - rec.robot_p[k, :2])))) if engaged else None)
    timeline = Timeline.from_log(rec.t_s, decisions, targets)
    assert np.isnan(timeline.distance_m[0]) and timeline.distance_m[10] == pytest.approx(targets[10].distance_m)
    assert timeline.threat_lidar[25] == pytest.approx(1.0) and timeline.beta[14] == pytest.approx(0.5)
    plain = plot_trajectory(tmp_path / "plain.png", rec).read_bytes()
    with_panel = plot_trajectory(tmp_path / "panel.png", rec, timeline=timeline).read_bytes()
    assert with_panel[:8] == PNG_MAGIC

    def height_px(png: bytes) -> int:
        return int.from_bytes(png[20:24], "big")  # IHDR height

    assert height_px(with_panel) > height_px(plain) + 150  # the panel is there, under the map


def test_the_timeline_distance_is_the_measured_one(tmp_path):
    """A ball 1 m out at 5 m/s (tests/engagement.py): under the map, the distance to the target
    is the measured ~1.0 m, and the forecast the tree acts on (~0.1 m) a second, labelled line."""
    from matplotlib.figure import Figure

    from engagement import FORECAST_M, MEASURED_M, engagement_ticks
    from aprebot.eval.missions.view_plot import Timeline, timeline_panel
    from aprebot.view import horizon_of, target_dict

    ticks = engagement_ticks()
    targets = [target_dict(t.target, t.frame, horizon_of(t.perception)) for t in ticks]
    tl = Timeline.from_log([t.t_s for t in ticks], [t.decision for t in ticks], targets)
    assert tl.distance_kind == "measured" and tl.distance_label == "distance to target, measured [m]"
    assert tl.distance_m[-1] == pytest.approx(MEASURED_M, abs=0.01)
    assert tl.distance_forecast_m[-1] == pytest.approx(FORECAST_M, abs=0.01)
    assert tl.forecast_label == "distance to forecast +0.37 s [m]"
    ax = Figure().add_subplot(1, 1, 1)
    timeline_panel(ax, tl)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert tl.distance_label in labels and tl.forecast_label in labels
    out = plot_trajectory(tmp_path / "e.png", small_record(), timeline=tl)
    assert out.read_bytes()[:8] == PNG_MAGIC


def test_the_mission_log_targets_carry_the_measured_state():
    """run_mission's TargetView (log.targets, what trial.py hands the plot) holds the measured
    state beside the forecast: the plot's distance is the measured one."""
    from engagement import FORECAST_M, HORIZON_S, MEASURED_M, engagement_ticks
    from aprebot.eval.missions.view_plot import Timeline
    from aprebot.record.tick import describe_tick
    from aprebot.robot.mission import forecast_horizon_s, target_view

    ticks = engagement_ticks()
    views = [target_view(t.frame, t.decision.target_id, forecast_horizon_s(t.perception)) for t in ticks]
    assert views[-1].predicted and views[-1].horizon_s == pytest.approx(HORIZON_S)
    assert views[-1].distance_now_m == pytest.approx(MEASURED_M, abs=0.01)
    tl = Timeline.from_log([t.t_s for t in ticks], [t.decision for t in ticks], views)
    assert tl.distance_kind == "measured" and tl.distance_m[-1] == pytest.approx(MEASURED_M, abs=0.01)
    assert tl.distance_forecast_m[-1] == pytest.approx(FORECAST_M, abs=0.01) and tl.horizon_s == pytest.approx(HORIZON_S)
    rec = describe_tick(ticks[-1])["target"]
    assert rec["p_now"] == [1.0, 0.1, 0.3] and rec["predicted"] and rec["distance_now_m"] == pytest.approx(MEASURED_M, abs=0.01)
