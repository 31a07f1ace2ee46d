"""Cyclone DDS types of the ROS 2 messages the bridge reads or writes and the Unitree SDK lacks,
written from the ROS 2 message definitions (``sensor_msgs``, ``std_msgs``).

ROS 2 over DDS (rmw_cyclonedds) names a topic ``rt/<name>`` (``/livox/lidar`` travels as
``rt/livox/lidar``) and a type ``<pkg>::msg::dds_::<Name>_``; the IDL structs below carry those
type names, so a ROS 2 node and this bridge see the same topics. ``std_msgs/Header``,
``builtin_interfaces/Time``, ``nav_msgs/Odometry`` and ``std_msgs/String`` come from
``unitree_sdk2py.idl``.

Byte payloads (``uint8[] data`` of an image or a point cloud, 0.3–0.4 MB a frame) are declared
``sequence<uint8>`` as ROS has them, so the type information on the wire is ROS's; but
cyclonedds' Python serializer would turn each byte into a Python int. :func:`_raw_bytes` gives
those members the byte-string coder instead (the same CDR bytes — a uint32 length, then the raw
bytes — ~20× faster); the field then holds ``bytes`` (anything with the buffer protocol may be
written). ``tests/test_go2_bridge.py`` checks the encoding is byte-identical to the plain one.
"""


from dataclasses import dataclass

import cyclonedds.idl as idl
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as types
from cyclonedds.idl._machinery import BytesMachine, StructMachine
from unitree_sdk2py.idl.std_msgs.msg.dds_ import Header_

__all__ = ["Header_", "Image_", "CameraInfo_", "RegionOfInterest_", "PointField_", "PointCloud2_", "Bool_",
           "ros_topic", "header_of", "pointcloud2_from", "image_from", "camera_info_from", "odometry_from"]


def ros_topic(name: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/livox/lidar`` → ``rt/livox/lidar``."""
    return "rt/" + name.lstrip("/")


@dataclass
@annotate.final
@annotate.autoid("sequential")
class RegionOfInterest_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.RegionOfInterest_"):
    """sensor_msgs/RegionOfInterest: a sub-window of the image, px."""

    x_offset: types.uint32
    y_offset: types.uint32
    height: types.uint32
    width: types.uint32
    do_rectify: bool


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Image_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.Image_"):
    """sensor_msgs/Image: ``height`` × ``width`` px, ``step`` bytes a row, ``encoding`` e.g. rgb8,
    16UC1, 32FC1."""

    header: Header_
    height: types.uint32
    width: types.uint32
    encoding: str
    is_bigendian: types.uint8
    step: types.uint32
    data: types.sequence[types.uint8]


@dataclass
@annotate.final
@annotate.autoid("sequential")
class CameraInfo_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.CameraInfo_"):
    """sensor_msgs/CameraInfo: intrinsics ``k`` (3×3 row-major), distortion ``d`` of
    ``distortion_model``, rectification ``r``, projection ``p`` (3×4)."""

    header: Header_
    height: types.uint32
    width: types.uint32
    distortion_model: str
    d: types.sequence[types.float64]
    k: types.array[types.float64, 9]
    r: types.array[types.float64, 9]
    p: types.array[types.float64, 12]
    binning_x: types.uint32
    binning_y: types.uint32
    roi: RegionOfInterest_


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PointField_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.PointField_"):
    """sensor_msgs/PointField: a named field at byte ``offset`` of each point, ``datatype`` 1–8
    (INT8 … FLOAT64), ``count`` elements."""

    name: str
    offset: types.uint32
    datatype: types.uint8
    count: types.uint32


@dataclass
@annotate.final
@annotate.autoid("sequential")
class PointCloud2_(idl.IdlStruct, typename="sensor_msgs.msg.dds_.PointCloud2_"):
    """sensor_msgs/PointCloud2: ``height`` × ``width`` points of ``point_step`` bytes."""

    header: Header_
    height: types.uint32
    width: types.uint32
    fields: types.sequence[PointField_]
    is_bigendian: bool
    point_step: types.uint32
    row_step: types.uint32
    data: types.sequence[types.uint8]
    is_dense: bool


@dataclass
@annotate.final
@annotate.autoid("sequential")
class Bool_(idl.IdlStruct, typename="std_msgs.msg.dds_.Bool_"):
    """std_msgs/Bool (the e-stop topic)."""

    data: bool


def _raw_bytes(cls, member: str) -> None:
    """Encode ``cls.member`` (declared ``sequence<uint8>``) with the byte-string coder: the same
    CDR bytes, no per-byte Python objects (see the module doc)."""
    cls.__idl__.populate()
    for machine in (cls.__idl__.v1_machine, cls.__idl__.v2_machine):
        if not isinstance(machine, StructMachine) or member not in machine.members_machines:
            raise TypeError(f"{cls.__name__}.{member}: not a plain struct member, cannot use the byte coder")
        machine.members_machines[member] = BytesMachine()


for _cls in (Image_, PointCloud2_):
    _raw_bytes(_cls, "data")


# -- from ROS-style message objects (rosbags type store classes, SimpleNamespace) to DDS structs:
# what the loopback stand-in publishes, and what a test sends. Field names are ROS's.

def header_of(msg) -> Header_:
    """The DDS header of a ROS-style message (``msg.header.stamp.sec/nanosec``, ``frame_id``)."""
    from unitree_sdk2py.idl.builtin_interfaces.msg.dds_ import Time_

    h = msg.header
    return Header_(Time_(int(h.stamp.sec), int(h.stamp.nanosec)), str(h.frame_id))


def _raw(data) -> bytes:
    import numpy as np

    return data if isinstance(data, bytes) else np.asarray(data, dtype=np.uint8).tobytes()


def pointcloud2_from(msg) -> PointCloud2_:
    """A ROS-style sensor_msgs/PointCloud2 as the DDS struct."""
    return PointCloud2_(header_of(msg), int(msg.height), int(msg.width),
                        [PointField_(str(f.name), int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields],
                        bool(msg.is_bigendian), int(msg.point_step), int(msg.row_step), _raw(msg.data),
                        bool(msg.is_dense))


def image_from(msg) -> Image_:
    """A ROS-style sensor_msgs/Image as the DDS struct."""
    return Image_(header_of(msg), int(msg.height), int(msg.width), str(msg.encoding), int(msg.is_bigendian),
                  int(msg.step), _raw(msg.data))


def camera_info_from(msg) -> CameraInfo_:
    """A ROS-style sensor_msgs/CameraInfo as the DDS struct."""
    roi = msg.roi
    return CameraInfo_(header_of(msg), int(msg.height), int(msg.width), str(msg.distortion_model),
                       [float(x) for x in msg.d], [float(x) for x in msg.k], [float(x) for x in msg.r],
                       [float(x) for x in msg.p], int(msg.binning_x), int(msg.binning_y),
                       RegionOfInterest_(int(roi.x_offset), int(roi.y_offset), int(roi.height), int(roi.width),
                                         bool(roi.do_rectify)))


def odometry_from(msg):
    """A ROS-style nav_msgs/Odometry as the SDK's DDS struct (``unitree_sdk2py.idl`` Odometry_)."""
    from unitree_sdk2py.idl.geometry_msgs.msg.dds_ import (Point_, Pose_, PoseWithCovariance_, Quaternion_, Twist_,
                                                           TwistWithCovariance_, Vector3_)
    from unitree_sdk2py.idl.nav_msgs.msg.dds_ import Odometry_

    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return Odometry_(header_of(msg), str(msg.child_frame_id),
                     PoseWithCovariance_(Pose_(Point_(float(p.x), float(p.y), float(p.z)),
                                               Quaternion_(float(o.x), float(o.y), float(o.z), float(o.w))),
                                         [float(x) for x in msg.pose.covariance]),
                     TwistWithCovariance_(Twist_(Vector3_(float(lin.x), float(lin.y), float(lin.z)),
                                                 Vector3_(float(ang.x), float(ang.y), float(ang.z))),
                                          [float(x) for x in msg.twist.covariance]))
