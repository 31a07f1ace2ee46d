"""The Omni baseline's observation (PD-RiskNet's point sets over a history) and its runtime method."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.frames import rig_from_config
from aprebot.core.messages import Perception, RobotState
from aprebot.methods import MethodError, check_method
from aprebot.methods import omni_features as of
from aprebot.methods.omni import OmniBaseline, load_omni


def test_farthest_point_sampling_starts_nearest_and_spreads():
    rng = np.random.default_rng(0)
    pts = np.r_[rng.normal([1.0, 0, 0], 0.01, (50, 3)), rng.normal([0, 2.0, 0], 0.01, (50, 3)),
                [[0.5, 0.0, 0.0]]]
    idx = of.farthest_point_sample(pts, 3)
    assert idx[0] == 100  # the point nearest the origin
    # the other two cover both clusters
    chosen = pts[idx[1:]]
    assert {int(np.argmin(np.linalg.norm(chosen - c, axis=1))) for c in ([1, 0, 0], [0, 2, 0])} == {0, 1}
    assert len(of.farthest_point_sample(pts[:2], 5)) == 2


def test_sorted_subsample_is_even_in_range_order():
    pts = np.c_[np.arange(3.0, 9.0, 0.01), np.zeros(600), np.zeros(600)]
    idx = of.sorted_subsample(pts, 7)
    r = pts[idx, 0]
    assert np.all(np.diff(r) > 0) and r[0] == pytest.approx(3.0) and r[-1] == pytest.approx(8.99)
    assert np.allclose(np.diff(r), np.diff(r)[0], atol=0.02)


def test_point_sets_split_by_range_and_flag_padding():
    pts = np.array([[1.0, 0, 0], [0, -2.0, 0.3], [4.0, 0, 0], [0, 9.0, 0], [20.0, 0, 0], [np.nan, 0, 0]])
    rows = of.point_sets(pts)
    assert rows.shape == (of.K_PROX + of.K_DIST, 4)
    prox, dist = rows[:of.K_PROX], rows[of.K_PROX:]
    assert prox[:, 3].sum() == 2 and dist[:, 3].sum() == 2  # 20 m is beyond MAX_RANGE_M, NaN dropped
    assert np.allclose(prox[prox[:, 3] > 0][:, :3] * of.SCALE_M, [[1, 0, 0], [0, -2, 0.3]], atol=1e-6)
    assert np.all(rows[rows[:, 3] == 0] == 0)


def test_history_picks_frames_by_lag_and_observation_is_in_the_body_frame():
    h = of.CloudHistory(0.5)
    for k in range(6):  # a point moving +x at 1 m/s, frames every 0.05 s
        h.add(k * 0.05, np.array([[2.0 + k * 0.05, 0.0, 0.3]]))
    frames = h.frames()
    assert [f[0, 0] for f in frames] == pytest.approx([2.25, 2.15, 2.05])
    # robot at (2, -1) facing +y: the point at (2.25, 0) is 1 m ahead and 0.25 m to the right
    obs = of.omni_observation(h, np.array([2.0, -1.0, 0.3]), math.pi / 2, (0.2, 0.0), (0.5, -0.5))
    assert obs.shape == (of.N_OBS,) and obs.dtype == np.float32
    first = obs[:4]
    assert first[:3] * of.SCALE_M == pytest.approx([1.0, -0.25, 0.0], abs=1e-5) and first[3] == 1
    assert obs[-4:] == pytest.approx([0.2, 0.0, 0.5, -0.5])
    empty = of.omni_observation(of.CloudHistory(), np.zeros(3), 0.0, (0, 0), (0, 0))
    assert np.all(empty == 0)


class _FakeSession:
    """An ONNX session stand-in: a fixed action, counting its calls."""

    def __init__(self, action):
        self.action, self.calls = np.asarray(action, dtype=np.float32), 0

    def get_inputs(self):
        class I:  # noqa: E742
            name = "obs"
        return [I()]

    def run(self, _, feeds):
        self.calls += 1
        assert feeds["obs"].shape == (1, of.N_OBS)
        return [self.action[None, :]]


def test_omni_method_holds_each_decision_two_ticks_and_labels_evasion(cfg):
    sess = _FakeSession([0.0, 0.8])
    base = OmniBaseline(cfg, rig_from_config(cfg), sess)
    base.history.add(0.0, np.array([[1.0, 0.0, 0.3]]))
    robot = RobotState(np.array([0.0, 0.0, 0.3]), np.zeros(3), 0.0)
    decisions = [base.step(Perception(0.02 * k, robot)) for k in range(4)]
    assert sess.calls == 2
    assert all(d.behaviour == "retreat" for d in decisions)
    assert decisions[0].v_cmd == pytest.approx([0.0, 0.8])
    idle = OmniBaseline(cfg, rig_from_config(cfg), _FakeSession([0.05, 0.0]))
    idle.history.add(0.0, np.zeros((0, 3)))
    assert idle.step(Perception(0.0, robot)).behaviour == "scan"


def test_a_missing_or_foreign_model_is_refused_with_its_name(tmp_path):
    with pytest.raises(MethodError, match="no such file"):
        load_omni(str(tmp_path / "nope.onnx"))
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(MethodError, match="bad.onnx: not a usable ONNX model"):
        load_omni(str(bad))
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node("Identity", ["obs"], ["action"])], "g",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, 3])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, 3])])
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    e = m.metadata_props.add()
    e.key, e.value = "features_version", "0"
    path = tmp_path / "old.onnx"
    onnx.save(m, str(path))
    with pytest.raises(MethodError, match="features version 0"):
        load_omni(str(path))


def test_registered_with_a_fixed_lidar_input():
    info = check_method("omni")
    assert info.perception == "lidar-raw"


def test_a_campaign_names_the_omni_model_it_ran(tmp_path):
    """A campaign made with another model is another campaign (never resumed as this one)."""
    from aprebot.eval.missions.campaign import campaign_identity
    from aprebot.paths import default_tree_path

    ids = []
    for k in range(2):
        model = tmp_path / f"m{k}.onnx"
        model.write_bytes(b"model %d" % k)
        cfg = load_config(sets=[f"omni.model={model}"])
        ids.append(campaign_identity(suite="quick", base_seed=0, perception="lidar-raw", tree=str(default_tree_path()),
                                     config=cfg, method="omni", faults=None))
    assert ids[0]["method_sha256"] != ids[1]["method_sha256"]
    assert "method_sha256" not in campaign_identity(suite="quick", base_seed=0, perception="lidar",
                                                    tree=str(default_tree_path()), config=load_config(),
                                                    method="aprebot", faults=None)
