"""ROS 2 messages at the boundary (aprebot.ros): conversions both ways, PointCloud2 layouts,
image encodings, camera distortion, CDR and message definitions, static TF, and sensor → host
time (ClockOffset)."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace as NS

import cv2
import numpy as np
import pytest

from aprebot.core.frames import CameraIntrinsics, LidarFrame, Odometry, RGBDFrame, VelocityCommand, rig_from_config
from aprebot.core.transforms import Transform, quat_to_matrix
from aprebot.perception.camera.depth_segment import Floor
from aprebot.ros import convert as rc
from aprebot.ros.clock import ClockOffset

PLUMB_BOB = (-0.28, 0.09, 0.0012, -0.0008, -0.02)
INTR = CameraIntrinsics(424, 240, 310.2, 309.7, 212.3, 121.9)


def _quat_rpy(roll, pitch, yaw):
    """(w, x, y, z) of Rz(yaw)·Ry(pitch)·Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _lidar(n=500, t_s=12.345678901, seed=0):
    rng = np.random.default_rng(seed)
    return LidarFrame(t_s, rng.uniform(-20, 20, (n, 3)).astype(np.float32),
                      np.sort(rng.uniform(0, 0.1, n)).astype(np.float32),
                      rng.integers(0, 256, n).astype(np.float32), "livox_frame")


def _cloud(rec: np.ndarray, fields, t_s=3.25, height=1, row_pad=0, bigendian=False, data_as=bytes):
    """A duck-typed PointCloud2 of structured records ``rec`` (height × width) with ``fields``
    (name, offset, datatype) and ``row_pad`` bytes at the end of each row."""
    width = rec.size // height
    step = rec.dtype.itemsize
    rows = rec.reshape(height, width).view(np.uint8).reshape(height, width * step)
    rows = np.concatenate([rows, np.full((height, row_pad), 0xAB, np.uint8)], axis=1)
    sec, nanosec = rc.s_to_stamp(t_s)
    return NS(header=NS(stamp=NS(sec=sec, nanosec=nanosec), frame_id="velodyne"), height=height, width=width,
              fields=[NS(name=n, offset=o, datatype=d, count=1) for n, o, d in fields], is_bigendian=bigendian,
              point_step=step, row_step=width * step + row_pad, data=data_as(rows.reshape(-1).tobytes()),
              is_dense=True)


# ---------------------------------------------------------------- time

def test_stamps_round_to_the_nanosecond_and_keep_nanosec_non_negative():
    assert rc.s_to_stamp(12.5) == (12, 500_000_000)
    assert rc.s_to_stamp(-0.25) == (-1, 750_000_000)
    assert rc.s_to_stamp(1.9999999999) == (2, 0)
    assert rc.stamp_to_s(rc.make_time(-0.25)) == -0.25
    t = 1.7e9 + 0.123456789
    assert abs(rc.stamp_to_s(rc.make_time(t)) - t) < 1e-6  # float64 resolution of an epoch time
    with pytest.raises(rc.MessageError, match="nanosec 1000000000"):
        rc.stamp_to_s(NS(sec=1, nanosec=1_000_000_000))
    with pytest.raises(rc.MessageError, match="not finite"):
        rc.s_to_stamp(float("nan"))


# ---------------------------------------------------------------- point clouds

def test_lidar_frame_round_trips_exactly_in_the_livox_layout():
    f = _lidar()
    msg = rc.lidar_to_pointcloud2(f)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, len(f), 26, 26 * len(f))
    assert [(p.name, p.offset, p.datatype) for p in msg.fields] == [
        ("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("tag", 16, 2), ("line", 17, 2),
        ("timestamp", 18, 8)]
    assert msg.header.frame_id == "livox_frame"
    ts = np.frombuffer(msg.data.tobytes(), np.uint8).reshape(-1, 26)[:, 18:].copy().view("<f8").ravel()
    stamp_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    assert np.allclose(ts - stamp_ns, f.t_offset_s.astype(float) * 1e9, atol=1e-3)  # absolute point time, ns
    back = rc.pointcloud2_to_lidar(rc.deserialize(rc.serialize(msg, "sensor_msgs/msg/PointCloud2"),
                                                  "sensor_msgs/msg/PointCloud2"))
    assert back.points.dtype == np.float32 and back.t_offset_s.dtype == np.float32
    assert np.array_equal(back.points, f.points)
    assert np.array_equal(back.t_offset_s, f.t_offset_s)
    assert np.array_equal(back.intensity, f.intensity)
    assert abs(back.t_s - f.t_s) < 1e-9 and back.frame_id == "livox_frame"


def test_empty_lidar_frame_round_trips():
    msg = rc.lidar_to_pointcloud2(LidarFrame.empty(1.0))
    back = rc.pointcloud2_to_lidar(msg)
    assert len(back) == 0 and back.points.shape == (0, 3) and back.t_s == 1.0


@pytest.mark.parametrize("bigendian", [False, True])
def test_pointcloud2_fields_are_read_by_name_with_padding_rows_and_byte_order(bigendian):
    o = ">" if bigendian else "<"
    dt = np.dtype({"names": ["intensity", "z", "ring", "x", "y", "timestamp"],
                   "formats": [o + "f4", o + "f8", o + "u2", o + "f4", o + "f4", o + "f8"],
                   "offsets": [0, 4, 12, 14, 18, 22], "itemsize": 32})  # reordered, z float64, 2 bytes padding
    rng = np.random.default_rng(3)
    rec = np.zeros(12, dtype=dt)
    xyz = rng.uniform(-5, 5, (12, 3)).astype(np.float32)
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec["intensity"], rec["ring"] = np.arange(12), 7
    stamp_ns = 3_250_000_000
    rec["timestamp"] = stamp_ns + np.arange(12) * 1e6  # 1 ms apart
    fields = [("ring", 12, 4), ("timestamp", 22, 8), ("x", 14, 7), ("y", 18, 7), ("z", 4, 8), ("intensity", 0, 7)]
    msg = _cloud(rec, fields, t_s=3.25, height=3, row_pad=5, bigendian=bigendian, data_as=list)
    f = rc.pointcloud2_to_lidar(msg)
    assert np.array_equal(f.points, xyz)
    assert np.allclose(f.t_offset_s, np.arange(12) * 1e-3, atol=1e-7)
    assert np.array_equal(f.intensity, np.arange(12, dtype=np.float32))
    assert f.frame_id == "velodyne" and f.t_s == 3.25


def test_pointcloud2_without_optional_fields_and_with_nan_points():
    dt = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3, "offsets": [0, 4, 8], "itemsize": 16})
    rec = np.zeros(4, dtype=dt)
    rec["x"] = [1, np.nan, 3, 4]
    msg = _cloud(rec, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], data_as=lambda b: np.frombuffer(b, np.uint8))
    f = rc.pointcloud2_to_lidar(msg)
    assert np.array_equal(f.points[:, 0], [1, 3, 4])  # the NaN point ("no return") is dropped
    assert not f.t_offset_s.any() and not f.intensity.any()


def test_bad_pointcloud2_gives_one_line_errors():
    msg = rc.lidar_to_pointcloud2(_lidar(100))
    short = NS(**{**vars(msg), "data": msg.data[:100]})
    with pytest.raises(rc.MessageError, match=r"^PointCloud2: data has 100 bytes, expected 2600 \(height 1 × row_step 2600\)$"):
        rc.pointcloud2_to_lidar(short)
    no_z = NS(**{**vars(msg), "fields": [p for p in msg.fields if p.name != "z"]})
    with pytest.raises(rc.MessageError, match="^PointCloud2: no field 'z'"):
        rc.pointcloud2_to_lidar(no_z)
    overflow = NS(**{**vars(msg), "fields": [NS(name="x", offset=24, datatype=7, count=1)] + list(msg.fields[1:])})
    with pytest.raises(rc.MessageError, match="field 'x' at offset 24 .* point_step 26"):
        rc.pointcloud2_to_lidar(overflow)
    bad_type = NS(**{**vars(msg), "fields": [NS(name="x", offset=0, datatype=9, count=1)] + list(msg.fields[1:])})
    with pytest.raises(rc.MessageError, match="field 'x' has datatype 9"):
        rc.pointcloud2_to_lidar(bad_type)


# ---------------------------------------------------------------- images

def _rgbd(seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (INTR.height, INTR.width, 3), dtype=np.uint8)
    depth = rng.uniform(0.2, 8.0, (INTR.height, INTR.width)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.05] = 0.0
    return RGBDFrame(7.125, rgb, depth, INTR, "camera_color_optical_frame")


def _image(pixels: np.ndarray, encoding: str, pad=0, t_s=7.125, bigendian=False):
    h, w = pixels.shape[:2]
    rows = np.ascontiguousarray(pixels).view(np.uint8).reshape(h, -1)
    rows = np.concatenate([rows, np.zeros((h, pad), np.uint8)], axis=1)
    sec, nanosec = rc.s_to_stamp(t_s)
    return NS(header=NS(stamp=NS(sec=sec, nanosec=nanosec), frame_id="cam"), height=h, width=w, encoding=encoding,
              is_bigendian=bigendian, step=rows.shape[1], data=rows.tobytes())


def test_rgbd_round_trips_exactly_through_rgb8_and_32fc1():
    f = _rgbd()
    image, depth, info = rc.rgbd_to_messages(f)
    assert (image.encoding, depth.encoding, info.distortion_model) == ("rgb8", "32FC1", "plumb_bob")
    assert image.step == 3 * INTR.width and depth.step == 4 * INTR.width
    msgs = [rc.deserialize(rc.serialize(m, t), t) for m, t in
            ((image, "sensor_msgs/msg/Image"), (depth, "sensor_msgs/msg/Image"), (info, "sensor_msgs/msg/CameraInfo"))]
    back = rc.messages_to_rgbd(*msgs)
    assert np.array_equal(back.rgb, f.rgb) and back.rgb.dtype == np.uint8
    assert np.array_equal(back.depth_m, f.depth_m) and back.depth_m.dtype == np.float32
    assert back.intrinsics == INTR and back.t_s == f.t_s and back.frame_id == "camera_color_optical_frame"


@pytest.mark.parametrize("encoding", ["bgr8", "rgba8", "bgra8", "mono8"])
def test_colour_encodings_with_row_padding_give_rgb(encoding):
    f = _rgbd(1)
    rgb = f.rgb if encoding != "mono8" else np.repeat(f.rgb[..., :1], 3, axis=2)
    px = {"bgr8": rgb[..., ::-1], "rgba8": np.dstack([rgb, np.full(rgb.shape[:2], 9, np.uint8)]),
          "bgra8": np.dstack([rgb[..., ::-1], np.full(rgb.shape[:2], 9, np.uint8)]), "mono8": rgb[..., 0]}[encoding]
    _, depth, info = rc.rgbd_to_messages(f)
    back = rc.messages_to_rgbd(_image(px, encoding, pad=8), depth, info)
    assert np.array_equal(back.rgb, rgb)
    assert back.frame_id == "cam"


@pytest.mark.parametrize("bigendian", [False, True])
def test_16uc1_depth_is_millimetres_and_holes_stay_zero(bigendian):
    f = _rgbd(2)
    mm = np.round(f.depth_m * 1000).astype(">u2" if bigendian else "<u2")
    image, _, info = rc.rgbd_to_messages(f)
    back = rc.messages_to_rgbd(image, _image(mm, "16UC1", pad=4, bigendian=bigendian), info)
    assert np.array_equal(back.depth_m, (mm.astype(float) / 1000).astype(np.float32))
    assert np.array_equal(back.depth_m == 0, f.depth_m == 0)


def test_non_finite_and_negative_32fc1_depth_are_holes():
    f = _rgbd(3)
    d = f.depth_m.copy()
    d[0, :3] = [np.nan, np.inf, -1.0]
    image, _, info = rc.rgbd_to_messages(f)
    back = rc.messages_to_rgbd(image, _image(d, "32FC1"), info)
    assert np.array_equal(back.depth_m[0, :3], [0, 0, 0]) and np.array_equal(back.depth_m[1:], f.depth_m[1:])


def test_bad_images_give_one_line_errors():
    f = _rgbd()
    image, depth, info = rc.rgbd_to_messages(f)
    yuv = NS(**{**vars(image), "encoding": "yuv422"})
    with pytest.raises(rc.MessageError, match=r"^Image: encoding 'yuv422' not supported \(rgb8, bgr8, rgba8, bgra8, mono8\)$"):
        rc.messages_to_rgbd(yuv, depth, info)
    with pytest.raises(rc.MessageError, match=r"^Image \(depth\): encoding '8UC1' not supported"):
        rc.messages_to_rgbd(image, NS(**{**vars(depth), "encoding": "8UC1"}), info)
    with pytest.raises(rc.MessageError, match="^Image: data has 100 bytes, expected"):
        rc.messages_to_rgbd(NS(**{**vars(image), "data": image.data[:100]}), depth, info)
    small = _image(f.depth_m[:, :-2], "32FC1")
    with pytest.raises(rc.MessageError, match=r"Image \(depth\): 422×240 px, the colour image 424×240"):
        rc.messages_to_rgbd(image, small, info)
    with pytest.raises(rc.MessageError, match="CameraInfo: k has fx 0.0"):
        rc.messages_to_rgbd(image, depth, NS(**{**vars(info), "k": np.zeros(9)}))


# ---------------------------------------------------------------- camera info and distortion

def test_camera_info_with_plumb_bob_distortion_backprojects_a_distorted_pixel_onto_its_point():
    k = CameraIntrinsics(640, 480, 615.3, 614.9, 322.4, 238.7, PLUMB_BOB, "plumb_bob")
    info = rc.deserialize(rc.serialize(rc.intrinsics_to_camera_info(k, 1.0, "cam"), "sensor_msgs/msg/CameraInfo"),
                          "sensor_msgs/msg/CameraInfo")
    assert info.distortion_model == "plumb_bob" and np.array_equal(info.d, PLUMB_BOB)
    got = rc.camera_info_to_intrinsics(info)
    assert got == k
    points = np.array([[0.9, -0.6, 2.0], [-1.3, 0.8, 3.1], [0.05, 0.02, 1.5], [1.9, 1.2, 4.0]])
    # the distorted pixels, by OpenCV (an independent implementation of the model)
    uv_cv, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), got.K, np.array(PLUMB_BOB))
    uv_cv = uv_cv.reshape(-1, 2)
    assert np.abs(got.project(points) - uv_cv).max() < 1e-9
    pinhole = CameraIntrinsics(640, 480, k.fx, k.fy, k.cx, k.cy)
    assert np.abs(pinhole.project(points) - uv_cv).max() > 5.0  # the distortion is several pixels here
    back = got.backproject(uv_cv[:, 0], uv_cv[:, 1], points[:, 2])
    assert np.abs(back - points).max() < 1e-6
    x, y = got.normalized(uv_cv[:, 0], uv_cv[:, 1])
    assert np.abs(x - points[:, 0] / points[:, 2]).max() < 1e-9 and np.abs(y - points[:, 1] / points[:, 2]).max() < 1e-9


@pytest.mark.parametrize("model,d", [("rational_polynomial", (0.4, -0.1, 0.001, 0.002, 0.01, 0.7, -0.05, 0.02)),
                                     ("equidistant", (-0.01, 0.02, -0.005, 0.001))])
def test_other_distortion_models_round_trip_through_camera_info(model, d):
    k = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, d, model)
    assert rc.camera_info_to_intrinsics(rc.intrinsics_to_camera_info(k, 0.0, "cam")) == k
    p = np.array([[0.7, 0.4, 1.8], [-0.9, -0.5, 2.2]])
    uv = k.project(p)
    assert np.abs(k.backproject(uv[:, 0], uv[:, 1], p[:, 2]) - p).max() < 1e-6


def test_zero_distortion_is_a_pinhole_and_keeps_every_number():
    info = rc.intrinsics_to_camera_info(INTR, 0.0, "cam")
    assert np.array_equal(info.d, np.zeros(5))
    assert rc.camera_info_to_intrinsics(info) == INTR  # () and "": the simulator's intrinsics
    zero = CameraIntrinsics(*[getattr(INTR, a) for a in ("width", "height", "fx", "fy", "cx", "cy")], (0.0,) * 5, "plumb_bob")
    p = np.random.default_rng(0).uniform([-2, -1, 0.5], [2, 1, 6], (50, 3))
    assert np.array_equal(zero.project(p), INTR.project(p))
    uv = INTR.project(p)
    assert np.array_equal(zero.backproject(uv[:, 0], uv[:, 1], p[:, 2]), INTR.backproject(uv[:, 0], uv[:, 1], p[:, 2]))


def test_camera_info_binning_and_roi_scale_the_intrinsics():
    full = rc.intrinsics_to_camera_info(CameraIntrinsics(1280, 720, 900.0, 900.0, 640.0, 360.0), 0.0, "cam")
    binned = NS(**{**vars(full), "binning_x": 2, "binning_y": 2,
                   "roi": NS(x_offset=100, y_offset=60, width=800, height=400, do_rectify=False)})
    k = rc.camera_info_to_intrinsics(binned)
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (400, 200, 450.0, 450.0, 270.0, 150.0)
    with pytest.raises(rc.MessageError, match="distortion_model 'kannala' not supported"):
        rc.camera_info_to_intrinsics(NS(**{**vars(full), "distortion_model": "kannala", "d": np.ones(4)}))


def test_camera_intrinsics_reject_bad_distortion():
    with pytest.raises(ValueError, match="distortion has 3 coefficients, plumb_bob takes 4 or 5"):
        CameraIntrinsics(10, 10, 5.0, 5.0, 5.0, 5.0, (0.1, 0.0, 0.0), "plumb_bob")
    with pytest.raises(ValueError, match="distortion_model 'kb' not supported"):
        CameraIntrinsics(10, 10, 5.0, 5.0, 5.0, 5.0, (0.1, 0.0, 0.0, 0.0), "kb")


def test_projection_never_folds_far_off_axis_rays_into_the_image():
    k = CameraIntrinsics(640, 480, 615.3, 614.9, 322.4, 238.7, PLUMB_BOB, "plumb_bob")
    # with k1 = −0.28 the polynomial turns back at a normalized radius of ~1.1: a ray at 80° off
    # axis would land near the centre of the image
    uv = k.project(np.array([[math.tan(math.radians(80)), 0.0, 1.0], [0.3, 0.1, 1.0]]))
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()


def test_the_floor_mask_follows_the_distorted_rays():
    k = CameraIntrinsics(160, 120, 120.0, 120.0, 80.0, 60.0, (-0.3, 0.1, 0.0, 0.0, 0.0), "plumb_bob")
    world_from_cam = Transform.mount(0.0, 0.0, 0.4, math.radians(25), optical=True)
    rng = np.random.default_rng(5)
    depth = rng.uniform(0.3, 3.0, (k.height, k.width)).astype(np.float32)
    floor = Floor(world_from_cam.R, world_from_cam.t, k, 0.04)
    got = floor.mask(10, 20, depth[20:100, 10:150])
    u, v = np.meshgrid(np.arange(10, 150), np.arange(20, 100))
    z_world = world_from_cam.apply(k.backproject(u, v, depth[20:100, 10:150]))[:, 2].reshape(got.shape)
    assert np.array_equal(got, z_world < 0.04)
    assert 0 < got.sum() < got.size
    # a pinhole gives the same mask as the (fx, fy, cx, cy) form, bit for bit
    pin = CameraIntrinsics(160, 120, 120.0, 120.0, 80.0, 60.0)
    assert np.array_equal(Floor(world_from_cam.R, world_from_cam.t, pin, 0.04).mask(10, 20, depth[20:100, 10:150]),
                          Floor(world_from_cam.R, world_from_cam.t, (120.0, 120.0, 80.0, 60.0), 0.04).mask(
                              10, 20, depth[20:100, 10:150]))


# ---------------------------------------------------------------- odometry and commands

def test_odometry_of_a_rotated_body_carries_its_twist_in_the_body_frame():
    q = _quat_rpy(0.1, -0.2, 2.3)
    odom = Odometry(4.5, np.array([1.0, -2.0, 0.3]), q, np.array([0.8, -0.4, 0.05]), np.array([0.01, -0.02, 0.7]))
    msg = rc.odometry_to_msg(odom)
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    o = msg.pose.pose.orientation
    assert np.allclose([o.w, o.x, o.y, o.z], q)
    lin = msg.twist.twist.linear
    assert np.allclose([lin.x, lin.y, lin.z], quat_to_matrix(q).T @ odom.v)  # REP 105: twist in base_link
    back = rc.msg_to_odometry(rc.deserialize(rc.serialize(msg, "nav_msgs/msg/Odometry"), "nav_msgs/msg/Odometry"))
    assert back.t_s == 4.5
    for a in ("p", "q", "v", "omega_body"):
        assert np.allclose(getattr(back, a), getattr(odom, a), atol=1e-12), a
    bad = rc.odometry_to_msg(odom)
    bad.pose.pose.orientation = NS(x=0.0, y=0.0, z=0.0, w=0.0)
    with pytest.raises(rc.MessageError, match="orientation: .* is not a unit quaternion"):
        rc.msg_to_odometry(bad)


def test_twist_round_trips_a_velocity_command():
    cmd = VelocityCommand(0.6, -0.25, 0.9)
    msg = rc.command_to_twist(cmd)
    assert (msg.linear.x, msg.linear.y, msg.angular.z) == (0.6, -0.25, 0.9)
    back = rc.twist_to_command(rc.deserialize(rc.serialize(msg, "geometry_msgs/msg/Twist"), "geometry_msgs/msg/Twist"))
    assert back == cmd
    assert rc.twist_to_command(NS(header=None, twist=msg)) == cmd  # a TwistStamped
    with pytest.raises(rc.MessageError, match="Twist.linear: x nan is not finite"):
        rc.twist_to_command(NS(linear=NS(x=float("nan"), y=0.0, z=0.0), angular=NS(x=0.0, y=0.0, z=0.0)))


# ---------------------------------------------------------------- static TF

def test_tf_static_round_trips_the_configured_rig(cfg):
    rig = rig_from_config(cfg)
    msg = rc.tf_static(rig, 0.0)
    assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == [
        ("base_link", "livox_frame"), ("base_link", "camera_color_optical_frame")]
    msg = rc.deserialize(rc.serialize(msg, "tf2_msgs/msg/TFMessage"), "tf2_msgs/msg/TFMessage")
    other = rig_from_config(cfg)
    other = type(other)(Transform(), Transform(), other.intrinsics)
    got = rc.rig_from_tf(msg, None, other)
    for a in ("body_from_lidar", "body_from_camera"):
        assert np.allclose(getattr(got, a).R, getattr(rig, a).R, atol=1e-12)
        assert np.allclose(getattr(got, a).t, getattr(rig, a).t, atol=1e-12)
    assert got.intrinsics == rig.intrinsics


def test_rig_from_tf_follows_a_chain_and_falls_back_for_a_missing_frame(cfg, capsys):
    rig = rig_from_config(cfg)
    link = Transform(quat_to_matrix(_quat_rpy(0.0, 0.3, 0.1)), np.array([0.3, 0.0, 0.05]))  # base ← camera_link
    optical = link.inverse().compose(rig.body_from_camera)  # camera_link ← optical
    chain = [rc._transform_stamped(0.0, "camera_link", "camera_color_optical_frame", optical),
             rc._transform_stamped(0.0, "/base_link", "camera_link", link)]
    msgs = [NS(transforms=chain[:1]), NS(transforms=chain[1:])]  # two /tf_static publishers
    got = rc.rig_from_tf(msgs, INTR, rig)
    assert np.allclose(got.body_from_camera.R, rig.body_from_camera.R, atol=1e-12)
    assert np.allclose(got.body_from_camera.t, rig.body_from_camera.t, atol=1e-12)
    assert got.body_from_lidar is rig.body_from_lidar and got.intrinsics is INTR
    assert "tf_frame_missing" in capsys.readouterr().err


# ---------------------------------------------------------------- CDR and definitions

def test_cdr_round_trips_every_built_message_byte_for_byte(cfg):
    image, depth, info = rc.rgbd_to_messages(_rgbd())
    built = [(rc.lidar_to_pointcloud2(_lidar(50)), "sensor_msgs/msg/PointCloud2"), (image, "sensor_msgs/msg/Image"),
             (depth, "sensor_msgs/msg/Image"), (info, "sensor_msgs/msg/CameraInfo"),
             (rc.odometry_to_msg(Odometry(1.0, np.zeros(3), np.array([1.0, 0, 0, 0]), np.ones(3), np.zeros(3))),
              "nav_msgs/msg/Odometry"),
             (rc.command_to_twist(VelocityCommand(0.1, 0.2, 0.3)), "geometry_msgs/msg/Twist"),
             (rc.tf_static(rig_from_config(cfg)), "tf2_msgs/msg/TFMessage")]
    for msg, typename in built:
        data = rc.serialize(msg, typename)
        assert isinstance(data, bytes) and data[:4] == b"\x00\x01\x00\x00"  # CDR little-endian
        assert rc.serialize(rc.deserialize(data, typename), typename) == data
        assert rc.serialize(rc.deserialize(bytearray(data), typename.replace("/msg/", "/")), typename) == data
    with pytest.raises(rc.MessageError, match="sensor_msgs/msg/Image: cannot deserialize 10 bytes"):
        rc.deserialize(data[:10], "sensor_msgs/msg/Image")
    with pytest.raises(rc.MessageError, match="'foo_msgs/Bar' is not in the ROS 2 Humble type store"):
        rc.serialize(msg, "foo_msgs/Bar")


def test_msgdef_is_the_concatenated_ros2msg_schema():
    text = rc.msgdef("sensor_msgs/msg/PointCloud2")
    assert text.startswith("std_msgs/Header header\n")
    assert "\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\n" in text
    assert "\nMSG: sensor_msgs/PointField\n" in text and "=" * 80 in text
    assert rc.msgdef("sensor_msgs/PointCloud2") == text


@pytest.mark.integration
def test_the_runtime_imports_without_rosbags():
    code = ("import sys; import aprebot.core.frames, aprebot.perception.camera.pipeline, aprebot.decision.controller, "
            "aprebot.ros, aprebot.ros.clock; bad = [m for m in sys.modules if m.split('.')[0] in ('rosbags', 'mcap')]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


# ---------------------------------------------------------------- sensor → host time

def test_clock_offset_recovers_the_offset_under_positive_delays():
    rng = np.random.default_rng(7)
    clock, offset, d_min = ClockOffset(window_s=2.0), 1234.5678, 0.0008
    assert not clock.ready and math.isnan(clock.offset_s)
    for i in range(400):  # 20 s at 20 Hz; delays 0.8 ms + exponential(3 ms)
        s = 50.0 + 0.05 * i
        clock.update(s, s + offset + d_min + rng.exponential(0.003))
    assert d_min <= clock.offset_s - offset < d_min + 0.0005
    assert clock.to_host(60.0) == pytest.approx(60.0 + offset + d_min, abs=0.0005)
    assert 0.001 < clock.jitter < 0.006 and clock.jumps == 0


def test_clock_offset_ignores_a_latency_spike_and_relocks_after_a_jump(capsys):
    rng = np.random.default_rng(8)
    clock = ClockOffset(window_s=2.0, jump_threshold_s=0.1, confirm_samples=5, name="livox")
    host = 1000.0
    sensor = 10.0

    def feed(n, offset, extra=0.0):
        nonlocal host, sensor
        for _ in range(n):
            host += 0.1
            sensor += 0.1
            clock.update(sensor, sensor + offset + 0.001 + extra + rng.exponential(0.002))

    feed(50, 990.0)
    feed(3, 990.0, extra=0.4)  # a 0.4 s latency spike for 3 frames: no jump
    assert clock.jumps == 0 and clock.offset_s == pytest.approx(990.001, abs=0.001)
    sensor = 0.0  # the driver restarts: the sensor clock runs back to 0
    feed(10, 1003.3)
    assert clock.jumps == 1 and clock.offset_s == pytest.approx(1003.301, abs=0.002)
    feed(10, 1003.3 - 0.5)  # the sensor clock steps forward by 0.5 s (a negative delay otherwise)
    assert clock.jumps == 2 and clock.offset_s == pytest.approx(1002.801, abs=0.002)
    feed(10, 1003.3)  # and back by 0.5 s: confirmed after 5 samples
    assert clock.jumps == 3 and clock.offset_s == pytest.approx(1003.301, abs=0.002)
    err = capsys.readouterr().err
    assert err.count("clock_jump") == 3 and "sensor time ran back" in err and "clock=livox" in err
    assert clock.update(float("nan"), host) == clock.offset_s and clock.bad_samples == 1
