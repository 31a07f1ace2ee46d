"""``aprebot train motions`` measures the motions' body trajectories in the MuJoCo Go2 (one bin,
few ticks here), and what it writes is what the planned reflex reads; a hop moves the body
box to its side, a crouch lowers its top, a walk moves it along its command; closed loop, the
planned reflex commits a motion against a ball and logs its plan."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aprebot.decision.reflex.motions import MotionTable
from aprebot.train.motions import measure_motions
from aprebot.train.settings import MotionsSettings


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    out = tmp_path_factory.mktemp("motions")
    cfg = MotionsSettings(vx_m_s=(0.0,), vy_m_s=(0.0,), yaw_rate_rad_s=(0.0,), entries=1, intensities=(1.0,),
                        horizon_ticks=25, workers=1)
    card = measure_motions(cfg, work_dir=out / "work", out_path=out / "motions.npz", command="test")
    assert json.loads((out / "motions.json").read_text())["sha256"] == card["sha256"]
    return MotionTable.load(out / "motions.npz")


def _index(table, name):
    return table.names.index(name)


@pytest.mark.integration
def test_the_hop_moves_the_body_to_its_side_and_the_crouch_lowers_it(table):
    left, right = _index(table, "hop_left_i1"), _index(table, "hop_right_i1")
    assert table.pose[left, 0, -1, 1] > 0.15 and table.pose[right, 0, -1, 1] < -0.15
    crouch = _index(table, "crouch_i1")
    assert table.box[crouch, 0, :, 5].min() < table.stand_box[5] - 0.1  # the top comes down
    walk = _index(table, "walk_front")
    assert table.pose[walk, 0, -1, 0] > 0.1  # 0.5 s of a forward step
    assert table.fell.max() <= 1.0 and np.all(table.energy_j > 0)
    # the box holds the base's own footprint every tick
    assert np.all(table.box[..., 0] < 0) and np.all(table.box[..., 1] > 0)


@pytest.mark.integration
def test_a_resumed_measurement_reuses_the_checkpoint(tmp_path):
    cfg = MotionsSettings.quick()
    a = measure_motions(cfg, work_dir=tmp_path / "w", out_path=tmp_path / "a.npz")
    b = measure_motions(cfg, work_dir=tmp_path / "w", out_path=tmp_path / "b.npz")
    assert a["bins_measured"] == a["bins"] > 0 and b["bins_measured"] == 0  # nothing measured again
    ta, tb = MotionTable.load(tmp_path / "a.npz"), MotionTable.load(tmp_path / "b.npz")
    assert np.array_equal(ta.box, tb.box)
