"""Depth BFS segmentation, 3-D state and camera–LiDAR fusion on generated depth images.

Depth images are ray-traced analytically (a sphere, an upright cylinder, a horizontal stick in
front of a floor and a far wall), so every expected value is known exactly.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.messages import TrackSet
from aprebot.perception.camera.state import VelocityEstimator, measure, parse_label_values, surface_offsets
from aprebot.perception.camera.depth_segment import Floor, choose_seed, segment_box, valid_depth
from aprebot.perception.fusion import CameraObservation, Fusion
from camera_scenes import CAM_H, INTR, WORLD_FROM_CAM, box_of, scene, sphere_box  # noqa: F401

CFG = load_config()
SEG = CFG.camera_state  # the segmentation's and the 3-D measurement's settings
OFFSETS = surface_offsets(SEG)
RATE_HZ = CFG.camera.rate_hz  # 15 Hz: fusion.confirm_s is 2 frames


def _measure(depth, box, label, ground=0.0):
    seg = segment_box(depth, box, SEG)
    assert seg is not None
    return seg, measure(seg, label, 0.0, INTR, WORLD_FROM_CAM, ground, SEG, OFFSETS)


@pytest.mark.parametrize("centre", [(2.0, 0.0, 0.6), (4.0, 0.8, 1.2), (6.0, -1.0, 0.11), (1.2, 0.2, 0.3)])
def test_ball_is_segmented_and_placed_at_its_centre(centre):
    r = 0.11
    depth = scene([("sphere", centre, r)])
    seg, m = _measure(depth, sphere_box(centre, r), "ball")
    assert not seg.fallback_seed
    assert np.linalg.norm(m.p - centre) < 0.02
    assert abs(m.r - r) < 0.01
    assert m.airborne == (centre[2] - r > 0.05)


def test_depth_hole_at_the_centre_pixel_uses_a_fallback_seed():
    centre, r = (2.5, 0.1, 0.5), 0.12
    depth = scene([("sphere", centre, r)])
    box = sphere_box(centre, r)
    cu, cv = int(round(0.5 * (box[0] + box[2]))), int(round(0.5 * (box[1] + box[3])))
    depth[cv - 1:cv + 2, cu - 1:cu + 2] = 0.0  # a 3 × 3 hole over the centre
    depth[cv + 3, cu] = np.nan  # and a NaN hole nearby
    seg, m = _measure(depth, box, "ball")
    assert seg.fallback_seed
    assert valid_depth(depth[seg.v, seg.u]).all()  # no hole joined the mask
    assert np.linalg.norm(m.p - centre) < 0.02


def test_holes_never_join_and_the_wall_behind_is_left_out():
    centre, r = (3.0, 0.0, 0.8), 0.15
    depth = scene([("sphere", centre, r)], wall_x=3.3)  # a wall only 15 cm behind the ball
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.05
    depth[holes] = 0.0
    box = sphere_box(centre, r)
    seg = segment_box(depth, box, SEG)
    assert seg is not None and not holes[seg.v, seg.u].any()
    assert seg.z.max() < centre[0] + 0.05  # the wall (depth 3.3 m) is not in the mask


def test_seed_behind_the_object_falls_back_to_the_near_pixels():
    roi = np.full((20, 20), 5.0, np.float32)
    roi[:, :8] = 2.0  # the object fills the left of the box; the centre pixel is background
    (u, v), fallback = choose_seed(roi, roi > 0, (10, 10), 0.8, 0.05)
    assert fallback and roi[v, u] == 2.0 and u == 7
    assert choose_seed(np.zeros((5, 5), np.float32), np.zeros((5, 5), bool), (2, 2), 0.5, 0.05) is None


def test_person_reference_point_radius_and_truncation():
    xy, r, h = (5.0, 0.3), 0.25, 1.7  # the camera (0.35 m up, 42° vertical view) sees all of them from 4 m
    depth = scene([("cylinder", xy, r, h)])
    box = box_of([(xy[0] - r, xy[1] + r, 0.0), (xy[0] - r, xy[1] - r, h)])
    seg, m = _measure(depth, box, "human")
    assert m.z_measured and not seg.touches[1]
    assert np.linalg.norm(m.p[:2] - xy) < 0.03
    assert abs(m.p[2] - 0.53 * h) < 0.05
    assert abs(m.r - r) < 0.03
    # closer, the head leaves the image: the height is then the prior
    xy2 = (2.0, 0.0)
    depth = scene([("cylinder", xy2, r, h)])
    box = box_of([(xy2[0] - r, xy2[1] + r, 0.05), (xy2[0] - r, xy2[1] - r, 0.05)])
    box[1] = 0.0
    seg, m = _measure(depth, box, "human")
    assert seg.touches[1] and not m.z_measured and m.p[2] == pytest.approx(0.9)  # the prior pelvis height
    assert np.linalg.norm(m.p[:2] - xy2) < 0.04


@pytest.mark.parametrize("distance", [1.2, 2.0, 3.5, 6.0])
def test_person_centre_from_the_silhouette_tangents_at_any_range(distance):
    # the mean of the seen surface lies k·r in front of the axis only far away; the tangent fit is exact
    xy, r, h = (distance, 0.3), 0.25, 1.7
    depth = scene([("cylinder", xy, r, h)])
    box = np.clip(box_of([(xy[0] - r, xy[1] + r, 0.0), (xy[0] - r, xy[1] - r, h)]), 0,
                  [INTR.width - 1, INTR.height - 1, INTR.width - 1, INTR.height - 1])
    floor = Floor(WORLD_FROM_CAM.R, WORLD_FROM_CAM.t, (INTR.fx, INTR.fy, INTR.cx, INTR.cy), 0.04)
    seg = segment_box(depth, box, SEG, floor)
    m = measure(seg, "human", 0.0, INTR, WORLD_FROM_CAM, 0.0, SEG, OFFSETS)
    assert np.linalg.norm(m.p[:2] - xy) < 0.012
    assert abs(m.r - r) < 0.012
    assert not seg.touches[0] and not seg.touches[2]  # the floor did not take the fill to the sides
    assert (seg.z > 0).all()


def test_floor_pixels_never_join_the_mask():
    xy, r, h = (2.5, 0.0), 0.25, 1.7
    depth = scene([("cylinder", xy, r, h)])
    box = box_of([(xy[0] - r, xy[1] + r, 0.0), (xy[0] - r, xy[1] - r, h)])
    box[[0, 2]] += (-40, 40)  # a loose box with floor on both sides of the feet
    floor = Floor(WORLD_FROM_CAM.R, WORLD_FROM_CAM.t, (INTR.fx, INTR.fy, INTR.cx, INTR.cy), 0.04)
    with_floor = segment_box(depth, box, SEG)
    without = segment_box(depth, box, SEG, floor)
    pw = WORLD_FROM_CAM.apply(INTR.backproject(without.u, without.v, without.z))
    assert pw[:, 2].min() > 0.03 and len(without) < len(with_floor)
    pw_all = WORLD_FROM_CAM.apply(INTR.backproject(with_floor.u, with_floor.v, with_floor.z))
    assert pw_all[:, 2].min() < 0.01  # the control: without the floor model the fill runs over the floor


def test_stick_is_reported_at_its_tip():
    tip, back = np.array([1.5, 0.1, 0.5]), np.array([3.0, 0.6, 0.5])
    depth = scene([("stick", tip, back, 0.02)])
    seg, m = _measure(depth, box_of([tip + (0, 0.03, 0.03), tip - (0, 0.03, 0.03), back]), "stick")
    assert np.linalg.norm(m.p[:2] - tip[:2]) < 0.06
    assert m.r < 0.05


def test_floor_points_are_not_the_object():
    centre, r = (2.0, 0.0, 0.12), 0.12  # a ball rolling on the floor: the fill reaches the floor
    depth = scene([("sphere", centre, r)])
    box = sphere_box(centre, r)
    box[3] += 6  # a loose box takes in a few floor rows
    _, m = _measure(depth, box, "ball")
    assert np.linalg.norm(m.p - centre) < 0.03


def test_empty_or_bad_boxes_give_no_mask():
    depth = scene([])
    assert segment_box(depth, (10, 200, 10, 200), SEG) is None  # a 1-px box on the floor: too small for a mask
    assert segment_box(depth, (np.nan, 0, 5, 5), SEG) is None
    assert segment_box(depth, (500, 300, 600, 400), SEG) is None  # outside the image
    assert segment_box(np.zeros_like(depth), (100, 100, 150, 150), SEG) is None  # all holes


def test_velocity_by_smoothed_differencing():
    rng = np.random.default_rng(1)
    est = VelocityEstimator(0.3)
    v_true = np.array([-1.2, 0.4, 0.0])
    for k in range(10):
        t = k / 15
        est.add(t, np.array([4.0, 0.0, 0.9]) + v_true * t + rng.normal(0, 0.01, 3))
    assert np.linalg.norm(est.velocity() - v_true) < 0.15
    # a ball in flight: the gravity-aware fit has no lag in v_z
    ball = VelocityEstimator(0.3)
    for k in range(10):
        t = k / 15
        ball.add(t, np.array([5 - 4 * t, 0.0, 1.0 + 3 * t - 4.905 * t * t]), ballistic=True)
    t_last = 9 / 15
    assert abs(ball.velocity()[2] - (3 - 9.81 * t_last)) < 1e-6
    assert np.allclose(VelocityEstimator(0.3).velocity(), 0)


def test_surface_offset_entries_are_checked(cfg):
    assert parse_label_values(["ball:0.5", "human:1"], "x") == {"ball": 0.5, "human": 1.0}
    with pytest.raises(ValueError, match="'ball'"):
        parse_label_values(["ball"], "camera_state.surface_offset")
    with pytest.raises(ValueError, match="ball:x"):
        parse_label_values(["ball:x"], "camera_state.surface_offset")
    surface_offsets(cfg.camera_state)


def _project(points_w):
    pc = WORLD_FROM_CAM.inverse().apply(points_w)
    return INTR.project(pc), pc[:, 2] > 0


def test_fusion_binds_the_camera_track_to_the_right_lidar_track():
    # two LiDAR tracks in view, 0.9 m apart; the camera sees the one on the right
    lidar = TrackSet.from_arrays([7, 9], [[3.0, 0.45, 0.6], [3.0, -0.45, 0.6]], np.zeros((2, 3)), [0.1, 0.1])
    ball = np.array([3.05, -0.42, 0.62])
    obs = CameraObservation(1, sphere_box(ball, 0.11), ball)
    fusion = Fusion(CFG.fusion, RATE_HZ)
    assert fusion.update([obs], lidar, _project) == {}  # pairing held one frame: not yet
    assert fusion.update([obs], lidar, _project) == {1: 9}
    # LiDAR track 9 dies: the camera keeps the id; a new LiDAR track on it takes over
    lidar2 = TrackSet.from_arrays([7, 12], [[3.0, 0.45, 0.6], [3.0, -0.4, 0.6]], np.zeros((2, 3)), [0.1, 0.1])
    assert fusion.update([obs], lidar2, _project)[1] in (9, 12)
    assert fusion.update([obs], lidar2, _project) == {1: 12}
    # drifting apart beyond the release gate unbinds
    far = TrackSet.from_arrays([12], [[3.0, -2.0, 0.6]], np.zeros((1, 3)), [0.1])
    assert fusion.update([obs], far, _project) == {}


def test_fusion_gates_on_projection_and_distance():
    ball = np.array([3.0, 0.0, 0.6])
    obs = CameraObservation(1, sphere_box(ball, 0.11), ball)
    fusion = Fusion(CFG.with_sets(["fusion.confirm_s=0.0"]).fusion, RATE_HZ)  # binds at once
    behind = TrackSet.from_arrays([3], [[-3.0, 0.0, 0.6]], np.zeros((1, 3)), [0.1])  # behind the camera
    assert fusion.update([obs], behind, _project) == {}
    along_ray = TrackSet.from_arrays([4], [[5.0, 0.0, 0.6 + 0.25 * 2 / 3]], np.zeros((1, 3)), [0.1])  # in the box, 2 m farther
    assert fusion.update([obs], along_ray, _project) == {}
    assert fusion.update([obs], TrackSet.empty(), _project) == {}
    ok = TrackSet.from_arrays([5], [[3.2, 0.05, 0.55]], np.zeros((1, 3)), [0.1])
    assert fusion.update([obs], ok, _project) == {1: 5}


def test_a_new_camera_track_on_the_object_takes_over_the_lidar_id():
    ball = np.array([3.0, 0.0, 0.6])
    lidar = TrackSet.from_arrays([5], [[3.1, 0.0, 0.6]], np.zeros((1, 3)), [0.1])
    fusion = Fusion(CFG.fusion, RATE_HZ)
    first = CameraObservation(1, sphere_box(ball, 0.11), ball)
    fusion.update([first], lidar, _project)
    assert fusion.update([first], lidar, _project) == {1: 5}
    second = CameraObservation(2, sphere_box(ball, 0.11), ball)  # ByteTrack restarted the box as track 2
    assert fusion.update([first, second], lidar, _project) == {1: 5}  # while 1 is measured it keeps the id
    assert fusion.update([second], lidar, _project) == {1: 5}  # 2 pairs once: not yet
    assert fusion.update([second], lidar, _project) == {2: 5}
