"""Config sections of the RGB-D active-focusing pathway (Alg. 2) and its fusion with the LiDAR.

``detector`` (a YOLO-format ONNX model and its class map), ``camera_tracking`` (ByteTrack on
image boxes), ``camera_state`` (depth BFS segmentation, back-projection, radius and velocity)
and ``fusion`` (which LiDAR track a camera track is). Registered into
:data:`aprebot.config.SCHEMA` through the ``aprebot.config`` entry point. Durations in s become frames
at ``camera.rate_hz``; pixel quantities are in the detector's input image unless named.
"""

from __future__ import annotations

from aprebot.config.schema import float_param, int_param, register_section
from aprebot.config.params import Param

#: Default class map: the project's own detector's classes, and the COCO names a stock YOLO
#: v8/v11 export uses for the same things (COCO has no stick).
DEFAULT_CLASS_MAP = ("human:human", "ball:ball", "stick:stick", "person:human", "sports ball:ball")

register_section(
    "detector",
    "2-D object detector on the RGB image: a YOLO v8/v11-layout ONNX model run by onnxruntime",
    [
        Param("model", str, "builtin", "-", "path of the ONNX model ('builtin': the project's own detector, trained on "
              "the simulator by `aprebot train detector`; relative paths are from the working directory)"),
        Param("class_map", list, list(DEFAULT_CLASS_MAP), "-", "'model class:label' pairs (class names from the "
              "model's metadata, or its class index); detections of classes not listed are dropped",
              item_type=str),
        float_param("score_min", 0.1, "-", "boxes scoring lower are dropped before NMS (ByteTrack's low-score stage uses "
           "the boxes down to this)", 0.0, 1.0, lo_open=True),
        float_param("nms_iou", 0.6, "-", "non-maximum suppression: a box overlapping a higher-scoring one of its class by "
           "more than this IoU is dropped", 0.0, 1.0, lo_open=True),
        int_param("max_detections", 50, "boxes", "at most this many boxes per image (highest scores first)", 1, 1000),
        int_param("threads", 1, "threads", "onnxruntime intra-op threads", 1, 64),
    ],
)

register_section(
    "camera_tracking",
    "ByteTrack on the detector's boxes: two-stage association (high- then low-score boxes), a Kalman "
    "filter on (cx, cy, aspect, height), a buffer keeping lost tracks",
    [
        float_param("high_score", 0.5, "-", "boxes at or above this score take part in the first association", 0, 1),
        float_param("low_score", 0.1, "-", "boxes between this and high_score are matched only in the second stage", 0, 1),
        float_param("new_track_score", 0.6, "-", "an unmatched box must score this to start a track", 0, 1),
        float_param("match_iou", 0.2, "-", "first stage: a pair needs at least this IoU (ByteTrack's match_thresh 0.8 is a "
           "cost, 1 − IoU)", 0, 1),
        float_param("low_match_iou", 0.5, "-", "second stage: a pair needs at least this IoU", 0, 1),
        float_param("unconfirmed_match_iou", 0.3, "-", "a track seen once needs at least this IoU to be confirmed", 0, 1),
        float_param("buffer_s", 1.0, "s", "a lost track is kept this long for re-association (ByteTrack's track_buffer)",
           0, 30),
        float_param("min_box_px", 4.0, "px", "boxes narrower or lower than this are ignored", 0, 100),
        float_param("velocity_diffusion", 2.9, "1/s^1.5", "Kalman process noise of the box velocity: its random walk "
           "per px of box height, σ of the change over 1 s (px/s per px, per √s); per frame it is this·rate^-1.5 "
           "(0.05 at 15 Hz, 0.018 at 30 Hz; ByteTrack's 1/160 per frame at 30 Hz, 1.03, suits walkers; a ball falling near the "
           "camera accelerates across the image)", lo=0, lo_open=True),
        float_param("buffer_scale", 0.5, "-", "association uses the IoU of the predicted and detected boxes each grown by "
           "this share of their width and height on each side (buffered IoU: a small fast ball moves more than its "
           "size between frames; 0: ByteTrack's plain IoU)", 0, 5),
    ],
)

register_section(
    "camera_state",
    "3-D state of a camera track: depth BFS segmentation seeded at the box centre, back-projection, "
    "camera → world, centroid, effective radius; velocity by a ballistic fit (a ball in the air), a constant-velocity "
    "fit (a stick's tip) or smoothed differencing (a person)",
    [
        float_param("depth_tol_m", 0.06, "m", "τ_depth: a pixel joins the mask when its depth differs from its neighbour's "
           "by less than this (cv2.floodFill, floating range)", 0.001, 1),
        float_param("roi_grow", 0.1, "-", "the mask may grow beyond the detector's box by this share of the box's size on "
           "each side (a tight box would cut the object, and with it its measured height)", 0, 1),
        float_param("max_depth_span_m", 1.2, "m", "mask pixels more than this behind the seed are dropped (a fill that "
           "leaked along a surface)", 0.05, 10),
        float_param("seed_window", 0.3, "-", "fallback seed: the valid pixel nearest the centre among the nearest-depth "
           "quarter of a central window this fraction of the box", 0.05, 1),
        float_param("ground_clear_m", 0.04, "m", "mask points lower than this above the LiDAR's ground estimate are the "
           "floor, not the object", 0, 0.5),
        int_param("min_pixels", 6, "px", "fewer mask pixels than this and the frame gives no 3-D measurement", 1, 10000),
        int_param("max_points", 3000, "points", "the mask is subsampled to at most this many points", 50, 1000000),
        Param("surface_offset", list, ["human:0.785", "ball:0.667", "stick:0.0"], "-",
              "'label:k': the centre lies k·r behind the mean of the seen surface along the line of sight "
              "(a cylinder π/4, a sphere 2/3; a stick is reported at its tip, nearest the robot)", item_type=str),
        float_param("human_reference_fraction", 0.53, "-", "a person's reference point (the pelvis, as the tracks report it) lies "
           "at this fraction of their height above the ground, measured when the top of their mask is in the image",
           0.05, 1.0),
        float_param("human_reference_height_m", 0.9, "m", "... and at this height above the ground when their head is above the "
           "image (a person closer than ~4 m in front of the 0.35 m high camera: a 1.7 m adult's pelvis)", 0.1, 2.0),
        float_param("radius_pad_m", 0.0, "m", "added to the radius measured across the line of sight", 0, 1),
        float_param("radius_gain", 0.3, "-", "weight of a new measurement in a track's running radius (exponential "
           "smoothing; 1: each frame's own)", 0, 1, lo_open=True),
        float_param("velocity_window_s", 0.3, "s", "a person's velocity: least-squares slope of the positions over this "
           "long", 0.05, 2),
        float_param("ballistic_window_s", 0.5, "s", "a ball in the air: least-squares ballistic fit (gravity known) over its "
           "measurements this long back, since its last ground contact", 0.05, 5),
        float_param("stick_window_s", 0.2, "s", "a stick's tip, and a ball on the ground: constant-velocity least-squares fit "
           "over this long", 0.05, 2),
        float_param("ballistic_gate_m", 0.4, "m", "a ball measured farther than this from its ballistic fit's prediction "
           "restarts the fit (caught, deflected, another object)", 0.05, 10),
        float_param("hold_s", 0.15, "s", "the camera has a target only while its newest 3-D measurement is at most this old "
           "(two frame gaps at 15 Hz, four at 30 Hz); in between the LiDAR's state stands in", 0.01, 5),
        float_param("max_gap_s", 0.35, "s", "a camera track without a 3-D measurement for this long is dropped (it keeps its "
           "binding to a LiDAR id until then)", 0.05, 5),
    ],
)

register_section(
    "fusion",
    "which LiDAR track a camera track is: projection of the LiDAR tracks into the image, 3-D gating, "
    "Hungarian assignment; a bound camera track reports under the LiDAR track's id, the two sensors' states combined "
    "per axis of the line of sight",
    [
        float_param("gate_m", 0.8, "m", "a camera track and a LiDAR track farther apart than this (3-D, m) are not "
           "the same object", 0.05, 10),
        float_param("box_margin", 0.25, "-", "the LiDAR track must project inside the box grown by this fraction of "
           "its size on each side", 0, 5),
        float_param("confirm_s", 0.13, "s", "a pairing must hold for this long of camera frames before the camera takes "
           "over (round(confirm_s · camera.rate_hz) frames, at least 1: 2 at 15 Hz, 4 at 30 Hz)", 0, 2),
        float_param("release_gate_m", 1.2, "m", "a bound pair drifting farther apart than this is unbound", 0.05, 10),
        Param("camera_only", bool, True, "-", "report a camera track with no LiDAR partner (an object the LiDAR misses) "
              "under its own id, −(camera track id), which no LiDAR id (≥ 1) can take; its threat is T^C"),
        float_param("camera_only_min_s", 0.2, "s", "a camera track needs this long of 3-D measurements before it is "
           "reported without a LiDAR partner (round(camera_only_min_s · camera.rate_hz) measurements, at least 1: 3 at "
           "15 Hz, 6 at 30 Hz)", 0, 2),
        Param("per_axis", bool, True, "-", "a bound track's state combines the camera's and the LiDAR's per axis of the "
              "camera's line of sight, each weighted by its inverse variance (false: the camera's replaces the LiDAR's)"),
        float_param("camera_range_m", 0.01, "m", "camera: σ of a 3-D measurement along the line of sight at 0 m", 0, 1),
        float_param("camera_range_per_m2", 0.004, "1/m", "camera: ... plus this times the range squared (a stereo depth's "
           "error grows with z²: the D435's per-pixel RMS error, subpixel·z²/(f·baseline), is ~0.005·z² m at 424 px wide "
           "(f ≈ 310 px, 50 mm, 0.08 px); a mask's centre averages many pixels)",
           0, 1),
        float_param("camera_across_m", 0.005, "m", "camera: σ of a 3-D measurement across the line of sight at 0 m", 0, 1),
        float_param("camera_across_rad", 0.003, "rad", "camera: ... plus this times the range (about a pixel)", 0, 0.1),
        float_param("lidar_range_m", 0.03, "m", "LiDAR: σ of a track's position along the camera's line of sight", 0.001, 1),
        float_param("lidar_across_m", 0.04, "m", "LiDAR: σ of a track's position across the line of sight at 0 m (its "
           "returns sample an object sparsely across its beams)", 0.001, 1),
        float_param("lidar_across_rad", 0.005, "rad", "LiDAR: ... plus this times the range", 0, 0.1),
        float_param("lidar_velocity_m_s", 0.3, "m/s", "LiDAR: σ of a track's velocity per axis", 0.001, 10),
        float_param("unknown_velocity_m_s", 5.0, "m/s", "σ of a camera track's velocity before it has one (a single "
           "measurement since it started or restarted)", 0.1, 100),
    ],
)
