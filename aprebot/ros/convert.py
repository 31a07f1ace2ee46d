"""ROS 2 messages ↔ APREBot frames, for the Go2 bridge, the recorder and replay.

Conventions at the boundary:

- Units SI and frames right-handed (REP 103); ``base_link`` is the body frame B (x forward, y
  left, z up), ``livox_frame`` the MID-360's (same axes as B), ``camera_color_optical_frame``
  the colour camera's optical frame C (x right, y down, z forward; depth is aligned to colour,
  so it shares this frame and these intrinsics). The odometry frame ``odom`` plays the world W.
- Odometry (REP 105, nav_msgs): the pose is ``header.frame_id`` ← ``child_frame_id`` and the twist
  is expressed in ``child_frame_id`` (the body), so the world velocity is v_W = R · v_B.
- Quaternions are (x, y, z, w) in ROS messages and (w, x, y, z) inside APREBot.
- Stamps are ``builtin_interfaces/Time`` (sec, nanosec ≥ 0; negative times have sec < 0).
- Livox ROS 2 driver clouds: x, y, z, intensity float32, tag, line uint8, timestamp float64 =
  absolute point time in ns (the header stamp is the frame's first point). A float64 holds whole
  ns exactly below 2^53 ns (104 days): simulated and replayed stamps round-trip exactly; an epoch
  stamp (~1.7e18 ns) keeps point times to 256 ns, as the driver itself does.

Message objects are duck-typed on reading (rosbags type store classes, cyclonedds IDL structs,
SimpleNamespace); ``data`` may be bytes, bytearray, a numpy uint8 array or a list of ints. Built
messages are classes of the rosbags ROS 2 Humble type store (:func:`typestore`), ready for
:func:`serialize`. Bad messages raise :class:`MessageError`, one line naming the message type,
the field and its value.
"""

from __future__ import annotations

import functools
import math

import numpy as np

try:
    from rosbags.typesys import Stores, get_typestore
except ImportError as exc:  # pragma: no cover - the extra is part of the test install
    raise ImportError(f"aprebot.ros needs the ROS extra: pip install 'aprebot[ros]' ({exc})") from exc

from aprebot.core.frames import CameraIntrinsics, LidarFrame, Odometry, RGBDFrame, SensorRig, VelocityCommand
from aprebot.core.log import get_logger
from aprebot.core.transforms import Transform, quat_to_matrix

__all__ = [
    "MAP", "ODOM", "BASE_LINK", "LIVOX_FRAME", "CAMERA_OPTICAL",
    "MessageError", "typestore", "stamp_to_s", "s_to_stamp", "make_time",
    "lidar_to_pointcloud2", "pointcloud2_to_lidar",
    "rgbd_to_messages", "messages_to_rgbd", "intrinsics_to_camera_info", "camera_info_to_intrinsics",
    "odometry_to_msg", "msg_to_odometry", "odometry_to_tf", "command_to_twist", "twist_to_command",
    "labels_to_image", "image_to_labels", "stamp_to_ns", "tf_static", "rig_from_tf", "serialize", "deserialize", "msgdef",
]

MAP = "map"
ODOM = "odom"
BASE_LINK = "base_link"
LIVOX_FRAME = "livox_frame"
CAMERA_OPTICAL = "camera_color_optical_frame"

_NS = 1_000_000_000


class MessageError(ValueError):
    """A ROS message APREBot cannot read: one line naming the message type, field and value."""


@functools.cache
def typestore():
    """The rosbags ROS 2 Humble type store: message classes, CDR and message definitions."""
    return get_typestore(Stores.ROS2_HUMBLE)


def _new(typename: str, **fields):
    return typestore().types[typename](**fields)


def _field(msg, name: str, what: str):
    try:
        return getattr(msg, name)
    except AttributeError:
        raise MessageError(f"{what}: no field {name!r}") from None


def _int(msg, name: str, what: str) -> int:
    value = _field(msg, name, what)
    try:
        out = int(value)
    except (TypeError, ValueError):
        raise MessageError(f"{what}: {name} {value!r} is not an integer") from None
    if out < 0:
        raise MessageError(f"{what}: {name} {out} is negative")
    return out


def _float(msg, name: str, what: str) -> float:
    value = _field(msg, name, what)
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise MessageError(f"{what}: {name} {value!r} is not a number") from None
    if not math.isfinite(out):
        raise MessageError(f"{what}: {name} {out} is not finite")
    return out


def _vec(msg, names, what: str) -> np.ndarray:
    return np.array([_float(msg, n, what) for n in names])


def _bytes(data, what: str) -> np.ndarray:
    """``data`` (bytes, bytearray, memoryview, numpy array, list of ints) as a flat uint8 array."""
    if isinstance(data, np.ndarray):
        if data.dtype.itemsize == 1:
            return np.ascontiguousarray(data).reshape(-1).view(np.uint8)
        if data.size and (data.dtype.kind not in "iu" or data.min() < 0 or data.max() > 255):
            raise MessageError(f"{what}: data of dtype {data.dtype} does not hold bytes (0-255)")
        return data.reshape(-1).astype(np.uint8)
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, dtype=np.uint8)
    try:
        return np.asarray(data, dtype=np.uint8).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise MessageError(f"{what}: data of type {type(data).__name__} is not a byte buffer") from None


# ---------------------------------------------------------------- time

def _stamp_s(stamp, what: str) -> float:
    sec, nanosec = _field(stamp, "sec", what), _field(stamp, "nanosec", what)
    try:
        sec, nanosec = int(sec), int(nanosec)
    except (TypeError, ValueError):
        raise MessageError(f"{what}: sec {sec!r}, nanosec {nanosec!r} are not integers") from None
    if not 0 <= nanosec < _NS:
        raise MessageError(f"{what}: nanosec {nanosec} is outside [0, 1e9)")
    return sec + nanosec / 1e9


def stamp_to_s(stamp) -> float:
    """A ``builtin_interfaces/Time`` (sec, nanosec) → s."""
    return _stamp_s(stamp, "Time")


def s_to_stamp(t_s: float) -> tuple[int, int]:
    """s → (sec, nanosec), rounded to the nearest ns; nanosec is in [0, 1e9), so a negative time
    has sec < 0 (−0.25 s → (−1, 750000000))."""
    t = float(t_s)
    if not math.isfinite(t):
        raise MessageError(f"Time: t_s {t} is not finite")
    sec = math.floor(t)
    nanosec = round((t - sec) * 1e9)  # t − floor(t) is exact in floating point
    if nanosec >= _NS:
        sec, nanosec = sec + 1, nanosec - _NS
    return int(sec), int(nanosec)


def stamp_to_ns(stamp) -> int:
    """A ROS stamp (sec, nanosec) → integer ns (exact: the key that pairs colour, depth and camera info)."""
    sec, nanosec = int(stamp.sec), int(stamp.nanosec)
    return sec * _NS + nanosec


def make_time(t_s: float):
    """A ``builtin_interfaces/msg/Time`` of ``t_s`` (s)."""
    sec, nanosec = s_to_stamp(t_s)
    return _new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)


def _header(t_s: float, frame_id: str):
    return _new("std_msgs/msg/Header", stamp=make_time(t_s), frame_id=str(frame_id))


def _header_of(msg, what: str):
    header = _field(msg, "header", what)
    stamp = _field(header, "stamp", f"{what}.header")
    return _stamp_s(stamp, f"{what}.header.stamp"), str(_field(header, "frame_id", f"{what}.header")), stamp


# ---------------------------------------------------------------- point clouds

#: sensor_msgs/PointField datatype → numpy type code.
_POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

#: The Livox ROS 2 driver's point (xfer_format 0, PointXYZRTLT): 26 bytes, packed.
_LIVOX_FIELDS = (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("intensity", 12, 7), ("tag", 16, 2),
                 ("line", 17, 2), ("timestamp", 18, 8))
_LIVOX_DTYPE = np.dtype({"names": [f[0] for f in _LIVOX_FIELDS],
                         "formats": ["<" + _POINTFIELD_TYPES[f[2]] for f in _LIVOX_FIELDS],
                         "offsets": [f[1] for f in _LIVOX_FIELDS], "itemsize": 26})


def lidar_to_pointcloud2(frame: LidarFrame, frame_id: str = LIVOX_FRAME):
    """A MID-360 frame → ``sensor_msgs/msg/PointCloud2`` in the Livox ROS 2 driver's layout
    (height 1, point_step 26, little-endian); stamp ``frame.t_s``, point ``timestamp`` = stamp +
    ``t_offset_s`` in ns; ``tag`` and ``line`` are 0 (APREBot frames do not carry them)."""
    pts = np.asarray(frame.points)
    n = pts.shape[0] if pts.ndim == 2 else -1
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MessageError(f"LidarFrame: points has shape {pts.shape}, expected (N, 3)")
    t_off = np.asarray(frame.t_offset_s).reshape(-1)
    inten = np.asarray(frame.intensity).reshape(-1)
    for name, arr in (("t_offset_s", t_off), ("intensity", inten)):
        if arr.shape[0] != n:
            raise MessageError(f"LidarFrame: {name} has {arr.shape[0]} values for {n} points")
    header = _header(frame.t_s, frame_id)
    rec = np.zeros(n, dtype=_LIVOX_DTYPE)
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec["intensity"] = inten
    rec["timestamp"] = float(stamp_to_ns(header.stamp)) + t_off.astype(np.float32).astype(np.float64) * 1e9
    PointField = typestore().types["sensor_msgs/msg/PointField"]
    fields = [PointField(name=name, offset=off, datatype=dt, count=1) for name, off, dt in _LIVOX_FIELDS]
    return _new("sensor_msgs/msg/PointCloud2", header=header, height=1, width=n, fields=fields,
                is_bigendian=False, point_step=26, row_step=26 * n, data=rec.view(np.uint8).reshape(-1).copy(),
                is_dense=bool(np.isfinite(pts).all()))


def _records(msg, what: str, wanted: tuple[str, ...], required: tuple[str, ...]) -> tuple[np.ndarray, set]:
    """The points of a PointCloud2 as a structured array of the ``wanted`` fields it has (by
    name, any offsets, datatypes and byte order), honouring point_step, row_step, height, width."""
    height, width = _int(msg, "height", what), _int(msg, "width", what)
    point_step, row_step = _int(msg, "point_step", what), _int(msg, "row_step", what)
    by_name = {}
    for f in _field(msg, "fields", what) or ():
        by_name.setdefault(str(_field(f, "name", f"{what}.fields")), f)
    for name in required:
        if name not in by_name:
            raise MessageError(f"{what}: no field {name!r} (fields: {', '.join(by_name) or 'none'})")
    order = ">" if bool(_field(msg, "is_bigendian", what)) else "<"
    names, formats, offsets = [], [], []
    for name in wanted:
        if name not in by_name:
            continue
        f = by_name[name]
        datatype = _int(f, "datatype", f"{what}: field {name!r}")
        offset = _int(f, "offset", f"{what}: field {name!r}")
        code = _POINTFIELD_TYPES.get(datatype)
        if code is None:
            raise MessageError(f"{what}: field {name!r} has datatype {datatype}, not a PointField type (1-8)")
        size = np.dtype(code).itemsize
        if offset + size > point_step:
            raise MessageError(f"{what}: field {name!r} at offset {offset} ({size} bytes) does not fit "
                               f"point_step {point_step}")
        names.append(name)
        formats.append(order + code)
        offsets.append(offset)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": max(point_step, 1)})
    buf = _bytes(_field(msg, "data", what), what)
    expected = height * row_step
    if buf.size != expected:
        raise MessageError(f"{what}: data has {buf.size} bytes, expected {expected} "
                           f"(height {height} × row_step {row_step})")
    n = height * width
    if n == 0:
        return np.zeros(0, dtype=dtype), set(names)
    if row_step < width * point_step:
        raise MessageError(f"{what}: row_step {row_step} is less than width {width} × point_step {point_step}")
    if row_step != width * point_step:  # padded rows: drop the padding
        buf = np.ascontiguousarray(buf.reshape(height, row_step)[:, :width * point_step]).reshape(-1)
    return np.frombuffer(buf, dtype=dtype, count=n), set(names)


def pointcloud2_to_lidar(msg) -> LidarFrame:
    """``sensor_msgs/PointCloud2`` → :class:`LidarFrame`: fields by name (x, y, z required;
    intensity and timestamp — absolute ns — optional, 0 without; others ignored), any datatypes,
    offsets, padding, byte order and rows; points with a non-finite coordinate (an organised
    cloud's "no return") are dropped. ``t_offset_s`` = timestamp − header stamp (s, float32),
    ``frame_id`` the header's."""
    what = "PointCloud2"
    t_s, frame_id, stamp = _header_of(msg, what)
    rec, have = _records(msg, what, ("x", "y", "z", "intensity", "timestamp"), ("x", "y", "z"))
    points = np.empty((rec.shape[0], 3), dtype=np.float32)
    points[:, 0], points[:, 1], points[:, 2] = rec["x"], rec["y"], rec["z"]
    if "timestamp" in have:
        t_off = ((rec["timestamp"].astype(np.float64) - float(stamp_to_ns(stamp))) * 1e-9).astype(np.float32)
    else:
        t_off = np.zeros(rec.shape[0], dtype=np.float32)
    intensity = rec["intensity"].astype(np.float32) if "intensity" in have else np.zeros(rec.shape[0], np.float32)
    keep = np.isfinite(points).all(axis=1)
    if not keep.all():
        points, t_off, intensity = points[keep], t_off[keep], intensity[keep]
    return LidarFrame(t_s, points, t_off, intensity, frame_id)


# ---------------------------------------------------------------- images

#: colour encoding → (bytes per pixel, channel order giving R, G, B)
_COLOUR = {"rgb8": (3, (0, 1, 2)), "bgr8": (3, (2, 1, 0)), "rgba8": (4, (0, 1, 2)), "bgra8": (4, (2, 1, 0)),
           "mono8": (1, (0, 0, 0))}
#: depth encoding → (element type, m per unit)
_DEPTH = {"16UC1": ("u2", 1e-3), "mono16": ("u2", 1e-3), "32FC1": ("f4", 1.0)}


def _pixels(msg, what: str, code: str, channels: int) -> np.ndarray:
    """The (height, width, channels) pixels of an Image (a view: copy before keeping)."""
    height, width, step = _int(msg, "height", what), _int(msg, "width", what), _int(msg, "step", what)
    elem = np.dtype(code).newbyteorder(">" if bool(_field(msg, "is_bigendian", what)) else "<")
    row = width * channels * elem.itemsize
    if step < row:
        raise MessageError(f"{what}: step {step} is less than width {width} × {channels * elem.itemsize} "
                           f"bytes per pixel")
    buf = _bytes(_field(msg, "data", what), what)
    if buf.size != height * step:
        raise MessageError(f"{what}: data has {buf.size} bytes, expected {height * step} "
                           f"(height {height} × step {step})")
    rows = buf.reshape(height, step)[:, :row]
    return np.ascontiguousarray(rows).view(elem).reshape(height, width, channels)


def _encoding(msg, what: str, table: dict) -> str:
    enc = str(_field(msg, "encoding", what))
    if enc not in table:
        raise MessageError(f"{what}: encoding {enc!r} not supported ({', '.join(table)})")
    return enc


def _image_msg(t_s: float, frame_id: str, pixels: np.ndarray, encoding: str):
    h, w = pixels.shape[:2]
    data = np.ascontiguousarray(pixels).reshape(-1).view(np.uint8)
    return _new("sensor_msgs/msg/Image", header=_header(t_s, frame_id), height=h, width=w, encoding=encoding,
                is_bigendian=0, step=data.size // max(h, 1), data=data.copy())


def labels_to_image(labels: np.ndarray, t_s: float, frame_id: str = CAMERA_OPTICAL):
    """An (H, W) label image (e.g. the depth masks, pixel = track id) → ``Image`` mono16."""
    return _image_msg(t_s, frame_id, np.asarray(labels, dtype="<u2"), "mono16")


def image_to_labels(msg) -> np.ndarray:
    """A mono16 ``Image`` → (H, W) uint16 (native byte order)."""
    _encoding(msg, "Image", {"mono16": None, "16UC1": None})
    return _pixels(msg, "Image", "u2", 1)[:, :, 0].astype(np.uint16)


def rgbd_to_messages(frame: RGBDFrame, frame_id: str = CAMERA_OPTICAL):
    """An aligned RGB-D frame → (colour ``Image`` rgb8, depth ``Image`` 32FC1 in m, ``CameraInfo``),
    all stamped ``frame.t_s`` in ``frame_id``; depth holes stay 0."""
    rgb, depth = np.asarray(frame.rgb), np.asarray(frame.depth_m)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise MessageError(f"RGBDFrame: rgb has shape {rgb.shape} and dtype {rgb.dtype}, expected (H, W, 3) uint8")
    if depth.shape != rgb.shape[:2]:
        raise MessageError(f"RGBDFrame: depth_m has shape {depth.shape}, rgb {rgb.shape[:2]}")
    image = _image_msg(frame.t_s, frame_id, rgb, "rgb8")
    depth_msg = _image_msg(frame.t_s, frame_id, depth.astype("<f4"), "32FC1")
    return image, depth_msg, intrinsics_to_camera_info(frame.intrinsics, frame.t_s, frame_id)


def messages_to_rgbd(image, depth, info) -> RGBDFrame:
    """Colour (rgb8, bgr8, rgba8, bgra8, mono8), aligned depth (16UC1 / mono16 in mm, 32FC1 in m)
    and their ``CameraInfo`` → :class:`RGBDFrame` at the colour image's stamp and frame; depth
    holes (0, NaN, inf, negative) become 0. The three must have the same size."""
    t_s, frame_id, _ = _header_of(image, "Image")
    enc = _encoding(image, "Image", _COLOUR)
    bpp, order = _COLOUR[enc]
    px = _pixels(image, "Image", "u1", bpp)
    rgb = px[..., list(order)] if enc != "rgb8" else px.copy()
    denc = _encoding(depth, "Image (depth)", _DEPTH)
    code, scale = _DEPTH[denc]
    raw = _pixels(depth, "Image (depth)", code, 1)[..., 0]
    if scale == 1.0:
        depth_m = raw.astype(np.float32)
    else:
        depth_m = (raw * scale).astype(np.float32)
    with np.errstate(invalid="ignore"):
        depth_m[~(np.isfinite(depth_m) & (depth_m > 0))] = 0.0
    intr = camera_info_to_intrinsics(info)
    if depth_m.shape != rgb.shape[:2]:
        raise MessageError(f"Image (depth): {depth_m.shape[1]}×{depth_m.shape[0]} px, the colour image "
                           f"{rgb.shape[1]}×{rgb.shape[0]} (depth must be aligned to colour)")
    if (intr.height, intr.width) != rgb.shape[:2]:
        raise MessageError(f"CameraInfo: {intr.width}×{intr.height} px, the colour image {rgb.shape[1]}×{rgb.shape[0]}")
    return RGBDFrame(t_s, rgb, depth_m, intr, frame_id)


def intrinsics_to_camera_info(k: CameraIntrinsics, t_s: float, frame_id: str = CAMERA_OPTICAL):
    """``CameraInfo`` of intrinsics ``k`` (K, D, distortion model; R identity, P = [K | 0]; a
    pinhole is ``plumb_bob`` with zero coefficients, as realsense-ros publishes aligned depth)."""
    d = tuple(k.distortion) or (0.0,) * 5
    model = k.distortion_model or ("rational_polynomial" if len(d) == 8 else "plumb_bob")
    K = np.array([k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0])
    P = np.array([k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    roi = _new("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return _new("sensor_msgs/msg/CameraInfo", header=_header(t_s, frame_id), height=int(k.height),
                width=int(k.width), distortion_model=model, d=np.array(d, dtype=np.float64), k=K,
                r=np.eye(3).reshape(-1), p=P, binning_x=0, binning_y=0, roi=roi)


#: ROS distortion_model names → CameraIntrinsics'; "fisheye" is how some drivers name equidistant.
_MODELS = {"plumb_bob": "plumb_bob", "rational_polynomial": "rational_polynomial", "equidistant": "equidistant",
           "fisheye": "equidistant"}


def camera_info_to_intrinsics(info) -> CameraIntrinsics:
    """``CameraInfo`` → :class:`CameraIntrinsics` of the published image: K (zero skew), D with
    its model (plumb_bob, rational_polynomial, equidistant; all-zero D is a pinhole), and binning
    and ROI applied (fx/b, (cx − x_offset)/b, the ROI's size / b)."""
    what = "CameraInfo"
    width, height = _int(info, "width", what), _int(info, "height", what)
    # ROS 2 names the matrices k, d; ROS 1 (a converted or AnyReader-read .bag) K, D
    K = np.asarray(_field(info, "k" if hasattr(info, "k") else "K", what), dtype=float).reshape(-1)
    if K.size != 9 or not np.isfinite(K).all():
        raise MessageError(f"{what}: k {K.tolist()} is not 9 finite numbers")
    fx, skew, cx, fy, cy = K[0], K[1], K[2], K[4], K[5]
    if not (fx > 0 and fy > 0):
        raise MessageError(f"{what}: k has fx {fx}, fy {fy} (an uncalibrated camera?)")
    if skew != 0.0:
        raise MessageError(f"{what}: k has skew {skew}; only zero skew is supported")
    d = tuple(float(c) for c in np.asarray(_field(info, "d" if hasattr(info, "d") else "D", what),
                                           dtype=float).reshape(-1))
    model = str(_field(info, "distortion_model", what))
    if not any(d):
        d, model = (), ""
    elif model not in _MODELS:
        raise MessageError(f"{what}: distortion_model {model!r} not supported ({', '.join(_MODELS)})")
    else:
        model = _MODELS[model]
    bx, by = (max(1, int(getattr(info, f"binning_{a}", 0) or 0)) for a in ("x", "y"))
    roi = getattr(info, "roi", None)
    rw, rh = (int(getattr(roi, "width", 0) or 0), int(getattr(roi, "height", 0) or 0)) if roi is not None else (0, 0)
    x0, y0 = (int(roi.x_offset), int(roi.y_offset)) if rw and rh else (0, 0)
    if rw and rh:
        width, height = rw, rh
    width, height = width // bx, height // by
    if width <= 0 or height <= 0:
        raise MessageError(f"{what}: image size {width}×{height} px (after binning and roi) is empty")
    try:
        return CameraIntrinsics(width, height, float(fx) / bx, float(fy) / by, (float(cx) - x0) / bx,
                                (float(cy) - y0) / by, d, model)
    except ValueError as exc:
        raise MessageError(f"{what}: {exc}") from None


# ---------------------------------------------------------------- odometry and commands

def _quat_msg(q_wxyz):
    w, x, y, z = (float(c) for c in q_wxyz)
    return _new("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w)


def _vector3(v, typename: str = "geometry_msgs/msg/Vector3"):
    x, y, z = (float(c) for c in v)
    return _new(typename, x=x, y=y, z=z)


def _unit_quat(msg, what: str) -> np.ndarray:
    """(w, x, y, z), normalised, of a ROS quaternion (x, y, z, w); one already of unit norm (within
    1e-12) is kept bit for bit, so a recorded pose replays exactly."""
    x, y, z, w = _vec(msg, ("x", "y", "z", "w"), what)
    q = np.array([w, x, y, z])
    n = float(np.linalg.norm(q))
    if not 0.5 < n < 1.5:
        raise MessageError(f"{what}: (x {x}, y {y}, z {z}, w {w}) is not a unit quaternion")
    return q if abs(n - 1.0) <= 1e-12 else q / n


def odometry_to_msg(odom: Odometry, frame_id: str = ODOM, child_frame_id: str = BASE_LINK):
    """:class:`Odometry` → ``nav_msgs/msg/Odometry``: pose in ``frame_id``, twist in
    ``child_frame_id`` (linear R^T · v_W, angular ω_B); covariances 0 (unknown)."""
    q = np.asarray(odom.q, dtype=float)
    R = quat_to_matrix(q / np.linalg.norm(q))
    pose = _new("geometry_msgs/msg/Pose", position=_vector3(odom.p, "geometry_msgs/msg/Point"),
                orientation=_quat_msg(q))
    twist = _new("geometry_msgs/msg/Twist", linear=_vector3(R.T @ np.asarray(odom.v, dtype=float)),
                 angular=_vector3(odom.omega_body))
    return _new("nav_msgs/msg/Odometry", header=_header(odom.t_s, frame_id), child_frame_id=str(child_frame_id),
                pose=_new("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)),
                twist=_new("geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)))


def odometry_to_tf(odom: Odometry, frame_id: str = ODOM, child_frame_id: str = BASE_LINK):
    """The odometry's pose as a ``tf2_msgs/msg/TFMessage`` (``frame_id`` ← ``child_frame_id`` at
    its stamp), for ``/tf``: what places the robot in Foxglove's 3-D panel."""
    tf = _new("geometry_msgs/msg/Transform", translation=_vector3(odom.p), rotation=_quat_msg(odom.q))
    ts = _new("geometry_msgs/msg/TransformStamped", header=_header(odom.t_s, frame_id),
              child_frame_id=str(child_frame_id), transform=tf)
    return _new("tf2_msgs/msg/TFMessage", transforms=[ts])


def msg_to_odometry(msg) -> Odometry:
    """``nav_msgs/Odometry`` → :class:`Odometry`: p and q from the pose, v_W = R · (body-frame
    linear twist), ω_B the angular twist, t_s the header stamp."""
    what = "Odometry"
    t_s, _, _ = _header_of(msg, what)
    pose = _field(_field(msg, "pose", what), "pose", f"{what}.pose")
    twist = _field(_field(msg, "twist", what), "twist", f"{what}.twist")
    p = _vec(_field(pose, "position", f"{what}.pose.pose"), "xyz", f"{what}.pose.pose.position")
    q = _unit_quat(_field(pose, "orientation", f"{what}.pose.pose"), f"{what}.pose.pose.orientation")
    v_body = _vec(_field(twist, "linear", f"{what}.twist.twist"), "xyz", f"{what}.twist.twist.linear")
    omega = _vec(_field(twist, "angular", f"{what}.twist.twist"), "xyz", f"{what}.twist.twist.angular")
    return Odometry(t_s, p, q, quat_to_matrix(q) @ v_body, omega)


def command_to_twist(cmd: VelocityCommand):
    """:class:`VelocityCommand` → ``geometry_msgs/msg/Twist`` (body frame: linear x, y m/s,
    angular z rad/s; a skill does not travel in a Twist)."""
    return _new("geometry_msgs/msg/Twist", linear=_vector3((cmd.vx, cmd.vy, 0.0)),
                angular=_vector3((0.0, 0.0, cmd.yaw_rate)))


def twist_to_command(msg) -> VelocityCommand:
    """``geometry_msgs/Twist`` (or a ``TwistStamped``) → :class:`VelocityCommand` (vx, vy,
    yaw_rate; the other components are dropped: the Go2 walks in the plane)."""
    what = "Twist"
    if not hasattr(msg, "linear") and hasattr(msg, "twist"):
        msg, what = msg.twist, "TwistStamped.twist"
    vx, vy = _vec(_field(msg, "linear", what), "xy", f"{what}.linear")
    (wz,) = _vec(_field(msg, "angular", what), "z", f"{what}.angular")
    return VelocityCommand(float(vx), float(vy), float(wz))


# ---------------------------------------------------------------- static transforms

def _quat_of_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def _transform_stamped(t_s: float, parent: str, child: str, T: Transform):
    tf = _new("geometry_msgs/msg/Transform", translation=_vector3(T.t), rotation=_quat_msg(_quat_of_matrix(T.R)))
    return _new("geometry_msgs/msg/TransformStamped", header=_header(t_s, parent), child_frame_id=str(child),
                transform=tf)


def tf_static(rig: SensorRig, t_s: float = 0.0, *, base_frame: str = BASE_LINK, lidar_frame: str = LIVOX_FRAME,
              camera_frame: str = CAMERA_OPTICAL):
    """The rig's mounts as a ``tf2_msgs/msg/TFMessage`` for ``/tf_static``: base_link ← livox_frame
    and base_link ← camera_color_optical_frame. Publish it only where no robot description
    (robot_state_publisher) or camera driver already gives these frames a parent: a TF frame
    has one parent."""
    return _new("tf2_msgs/msg/TFMessage", transforms=[
        _transform_stamped(t_s, base_frame, lidar_frame, rig.body_from_lidar),
        _transform_stamped(t_s, base_frame, camera_frame, rig.body_from_camera),
    ])


def _frame_name(name) -> str:
    return str(name).lstrip("/")


def rig_from_tf(tf_msg, intrinsics: CameraIntrinsics | None, fallback: SensorRig, *, base_frame: str = BASE_LINK,
                lidar_frame: str = LIVOX_FRAME, camera_frame: str = CAMERA_OPTICAL) -> SensorRig:
    """The :class:`SensorRig` from static transforms: ``tf_msg`` is a ``TFMessage`` or a list of
    them (``/tf_static`` has one per publisher). Each sensor frame is followed up its parents to
    ``base_frame`` (so base_link → camera_link → camera_color_optical_frame works); a sensor the
    transforms do not reach keeps ``fallback``'s mount (logged), and ``intrinsics`` None keeps
    ``fallback.intrinsics``."""
    messages = [tf_msg] if hasattr(tf_msg, "transforms") else list(tf_msg)
    parent_of: dict[str, tuple[str, Transform]] = {}
    for m in messages:
        for i, ts in enumerate(_field(m, "transforms", "TFMessage")):
            what = f"TFMessage.transforms[{i}]"
            parent = _frame_name(_field(_field(ts, "header", what), "frame_id", f"{what}.header"))
            child = _frame_name(_field(ts, "child_frame_id", what))
            tf = _field(ts, "transform", what)
            t = _vec(_field(tf, "translation", f"{what}.transform"), "xyz", f"{what}.transform.translation")
            q = _unit_quat(_field(tf, "rotation", f"{what}.transform"), f"{what}.transform.rotation")
            parent_of[child] = (parent, Transform(quat_to_matrix(q), t))

    def body_from(frame: str, default: Transform) -> Transform:
        T, f, seen = Transform(), frame, set()
        while f != base_frame:
            if f in seen or f not in parent_of:
                get_logger("aprebot.ros").warning(
                    "tf_frame_missing", frame=frame, base=base_frame,
                    reason="loop in the transforms" if f in seen else f"no transform gives {f!r} a parent",
                    action="the configured mount is used")
                return default
            seen.add(f)
            parent, T_pc = parent_of[f]
            T, f = T_pc.compose(T), parent
        return T

    return SensorRig(body_from(lidar_frame, fallback.body_from_lidar),
                     body_from(camera_frame, fallback.body_from_camera),
                     intrinsics if intrinsics is not None else fallback.intrinsics)


# ---------------------------------------------------------------- CDR and definitions

def _typename(typename: str) -> str:
    """'sensor_msgs/PointCloud2' or 'sensor_msgs/msg/PointCloud2' → the latter; MessageError if unknown."""
    parts = str(typename).split("/")
    name = "/".join((parts[0], "msg", parts[1])) if len(parts) == 2 else str(typename)
    if name not in typestore().types:
        raise MessageError(f"message type {typename!r} is not in the ROS 2 Humble type store")
    return name


def serialize(msg, typename: str) -> bytes:
    """A message → CDR bytes (little-endian, with the 4-byte encapsulation header, as rosbag2 and
    DDS carry it)."""
    name = _typename(typename)
    try:
        return bytes(typestore().serialize_cdr(msg, name))
    except Exception as exc:  # rosbags raises AttributeError, struct.error, its own errors on a bad message
        raise MessageError(f"{name}: cannot serialize {type(msg).__name__}: {type(exc).__name__}: {exc}") from None


def deserialize(data, typename: str):
    """CDR bytes → a message of the type store."""
    name = _typename(typename)
    try:
        return typestore().deserialize_cdr(_bytes(data, name).tobytes(), name)
    except Exception as exc:  # rosbags raises struct.error, IndexError, its own errors on bad bytes
        raise MessageError(f"{name}: cannot deserialize {len(data)} bytes: {type(exc).__name__}: {exc}") from None


def msgdef(typename: str) -> str:
    """The ROS 2 ``.msg`` definition of ``typename`` with its dependencies appended (each after a
    line of 80 '=' and ``MSG: pkg/Type``): the ``ros2msg`` schema rosbag2 writes into MCAP."""
    return typestore().generate_msgdef(_typename(typename), ros_version=2)[0]

