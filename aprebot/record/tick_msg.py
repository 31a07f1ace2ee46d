"""The ``/aprebot/tick`` record as a ROS 2 message of this project: ``aprebot_msgs/msg/Tick``.

The definitions (:data:`MSG_FILES`) are those of the ROS 2 package ``ros/aprebot_msgs`` (a
workspace builds it as it builds any message package; ``tests/test_ros2_tools.py`` checks the two
agree). :func:`typestore` is the rosbags ROS 2 Humble type store with them registered;
:func:`tick_msgdef` the ``ros2msg`` schema a recording embeds (the definitions concatenated,
each after a line of 80 '=' and ``MSG: pkg/Type``, as rosbag2 writes them); :func:`tick_to_cdr`
turns a tick object (:func:`aprebot.robot.tick.describe_tick`'s layout) into CDR bytes and
:func:`tick_from_cdr` back.

The message has no null: an absent float is NaN, an absent string "", an optional value a
``[<=1]`` sequence, and a list that a tick may lack (LiDAR clusters, camera boxes) has a
``has_*`` flag. :func:`tick_from_msg` gives the tick object back with the nulls where they were:
what the record held, float for float (a reflex plan's empty candidate list is left out).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from aprebot.record.topics import TICK_TYPE
from aprebot.ros import convert

__all__ = ["PACKAGE", "TICK_TYPE", "MSG_FILES", "TickMessageError", "typestore", "tick_msgdef", "tick_to_msg",
           "tick_from_msg", "tick_to_cdr", "tick_from_cdr"]

PACKAGE = "aprebot_msgs"
_SEP = "=" * 80 + "\n"


class TickMessageError(ValueError):
    """A tick that cannot be turned into the message, or bytes that are not one (one line)."""


#: ``msg/<name>.msg`` of the aprebot_msgs package, by name.
MSG_FILES = {
    "Tick": """\
# One control tick of APREBot (topic /aprebot/tick): what the robot consumed, what perception
# saw and what the controller decided. World frame W (the odometry frame), SI units (m, m/s,
# rad, s). A float64 that is NaN is unknown or absent; a [<=1] sequence is an optional value.

std_msgs/Header header        # stamp: the tick on the robot clock; frame_id: the world frame (odom)
float64 t_s                   # the tick on the robot clock, s (exact)

# the exact stamps (s) of the frames the tick consumed; NaN: none of that kind this tick
float64 odom_stamp_s
float64 lidar_stamp_s
float64 rgbd_stamp_s

bool skill_before             # an evasive skill owned the legs before the command was sent
bool skill_after              # and after it
string skill_started          # the skill the command started this tick ("": none)

RobotState[<=1] robot         # the robot as perception saw it (empty: no perception frame)
Decision decision             # what the controller decided
float64[3] command            # the command sent: vx, vy (m/s, body frame), yaw rate (rad/s)
Target[<=1] target            # the engaged target (empty: none)
Track[] tracks                # every LiDAR and camera track

bool has_clusters             # the tick processed a LiDAR frame: clusters are its clusters
Cluster[] clusters
bool has_camera               # the tick processed an RGB-D frame: camera holds its tracked boxes
CameraBox[] camera

TreeStatus[<=1] tree          # the status of every node of the behaviour tree (empty: no tree)
""",
    "RobotState": """\
# The robot's base as perception saw it at the tick (world frame W).

float64[3] p                  # position, m
float64[3] v                  # velocity, m/s
float64 yaw                   # heading, rad
""",
    "Decision": """\
# What the controller decided at one tick.

float64 t_s                   # the decision's time, s (robot clock)
string behaviour              # scan, track, reorient, retreat, reflex (or a baseline's own)
bool has_target               # target_id names the engaged track
int64 target_id
float64 threat_lidar          # T^L: the highest LiDAR threat
float64 threat                # T: the fused threat of the target
float64 beta                  # β: the blend towards evasion, 0..1
float64 yaw_rate              # rad/s, + counter-clockwise
float64[2] v_cmd              # vx, vy, m/s, body frame
SkillCommand[<=1] skill       # the evasive skill asked for this tick (empty: none)
ReflexPlan[<=1] reflex_plan   # the planning reflex's view this tick (empty: none)
""",
    "SkillCommand": """\
# A request to run one evasive skill now.

string name                   # the skill: hop, crouch, jump, backoff or dash
float64 direction             # hop: +1 left, -1 right; ignored by the others
float64 intensity             # 0..1
""",
    "ReflexPlan": """\
# The planning reflex's view of one tick: its mode, the motion it chose and the candidates'
# predicted clearances (m). Absent values: "" for a string, -1 for an index, NaN for a float.

string mode                   # clear, walk, wait, commit, none, skill running, skill asked
string choice                 # the motion chosen
int32 commit                  # the chosen motion's index
float64 clear_m               # the chosen motion's predicted clearance, m
float64 carry_on_m            # the clearance of carrying on as now, m
int32 entry_bin               # the motion table's entry bin
float64 latest_start_s        # wait: the latest start that still clears, s from now
string[] candidate_names      # the best candidates, best first
float64[] candidate_clear_m   # their clearances, m
""",
    "Target": """\
# The engaged target (world frame W). p, v and distance_m are the state the tree acts on: the
# forecast horizon_s ahead when predicted; p_now, v_now and distance_now_m the state as measured
# at the tick.

int64 id                      # the track's id
string source                 # lidar or camera
float64[3] p                  # m
float64[3] v                  # m/s
float64 r                     # radius, m
float64 distance_m            # horizontal distance from the robot's base, m
bool has_measured             # p_now, v_now, distance_now_m, predicted and horizon_s are given
float64[3] p_now              # m
float64[3] v_now              # m/s
float64 distance_now_m        # m
bool predicted                # p and v are a forecast
float64 horizon_s             # how far ahead the forecast is, s (NaN: not forecast, or unknown)
""",
    "Track": """\
# One tracked obstacle (world frame W).

int64 id                      # the track's id (a camera track refines the LiDAR track of its id)
string source                 # lidar or camera
float64[3] p                  # position, m
float64[3] v                  # velocity, m/s
float64 r                     # radius, m
string label                  # the camera's class label ("": none)
float64 threat                # the track's threat, 0..1 (NaN: unknown)
float64 ttc_s                 # its time to contact, s (NaN: unknown, or it never reaches the robot)
""",
    "Cluster": """\
# One cluster of the tick's LiDAR frame (world frame W).

float64[3] center             # m
float64[3] box_min            # the axis-aligned box round its points, m
float64[3] box_max
uint32 n_points
""",
    "CameraBox": """\
# One tracked box of the tick's colour image.

int64 track_id                # the ByteTrack id
float64[4] xyxy               # pixels: left, top, right, bottom
string label                  # the detector's class label
float64 score                 # the detector's confidence, 0..1
uint32 mask_px                # pixels of its depth mask
""",
    "TreeStatus": """\
# The status of every node of the behaviour tree after the tick, depth first.

string status                 # the root's: SUCCESS, FAILURE, RUNNING or INVALID
TreeNode[] nodes
""",
    "TreeNode": """\
# One node of the behaviour tree and its status after the tick.

uint16 depth                  # 0: the root
string name
string node_type              # its py_trees class
string status                 # SUCCESS, FAILURE, RUNNING or INVALID (not ticked)
""",
}


@functools.cache
def typestore():
    """The rosbags ROS 2 Humble type store (:func:`aprebot.ros.convert.typestore`) with the
    aprebot_msgs types registered."""
    from rosbags.typesys import get_types_from_msg

    store = convert.typestore()
    types = {}
    for name, text in MSG_FILES.items():
        types.update(get_types_from_msg(text, f"{PACKAGE}/msg/{name}"))
    store.register(types)
    return store


@functools.cache
def tick_msgdef() -> str:
    """The ``ros2msg`` schema of :data:`TICK_TYPE`: Tick.msg, then every type it uses after a
    line of 80 '=' and ``MSG: pkg/Type`` (this package's with their comments)."""
    parts = typestore().generate_msgdef(TICK_TYPE, ros_version=2)[0].split(_SEP)
    out = [MSG_FILES["Tick"]]
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        pkg, _, name = head[len("MSG: "):].partition("/")
        out.append(f"{head}\n{MSG_FILES[name] if pkg == PACKAGE else body}")
    return _SEP.join(out)


# ---------------------------------------------------------------- tick object → message

def _num(x, default: float = math.nan) -> float:
    return default if x is None else float(x)


def _vec(x, n: int) -> np.ndarray:
    out = np.full(n, math.nan)
    if x is not None:
        v = np.asarray(x, dtype=float).reshape(-1)
        if v.size != n:
            raise TickMessageError(f"expected {n} numbers, found {v.size}")
        out[:] = v
    return out


def _types():
    return typestore().types


def _msg(_type: str, **fields):
    return _types()[f"{PACKAGE}/msg/{_type}"](**fields)


def _robot(r: dict):
    return _msg("RobotState", p=_vec(r.get("p"), 3), v=_vec(r.get("v"), 3), yaw=_num(r.get("yaw")))


def _skill(s: dict):
    return _msg("SkillCommand", name=str(s.get("name", "")), direction=_num(s.get("direction")),
                intensity=_num(s.get("intensity")))


def _plan(p: dict):
    cands = p.get("candidates") or {}
    return _msg("ReflexPlan", mode=str(p.get("mode", "")), choice=str(p.get("choice") or ""),
                commit=int(p.get("commit", -1)), clear_m=_num(p.get("clear_m")), carry_on_m=_num(p.get("carry_on_m")),
                entry_bin=int(p.get("bin", -1)), latest_start_s=_num(p.get("latest_start_s")),
                candidate_names=[str(n) for n in cands], candidate_clear_m=np.array([float(c) for c in cands.values()]))


def _decision(d: dict):
    tid = d.get("target_id")
    return _msg("Decision", t_s=_num(d.get("t")), behaviour=str(d.get("behaviour", "")), has_target=tid is not None,
                target_id=-1 if tid is None else int(tid), threat_lidar=_num(d.get("threat_lidar")),
                threat=_num(d.get("threat")), beta=_num(d.get("beta")), yaw_rate=_num(d.get("yaw_rate")),
                v_cmd=_vec(d.get("v_cmd"), 2), skill=[_skill(d["skill"])] if d.get("skill") else [],
                reflex_plan=[_plan(d["reflex_plan"])] if d.get("reflex_plan") else [])


def _target(t: dict):
    measured = "p_now" in t
    return _msg("Target", id=int(t["id"]), source=str(t.get("source", "")), p=_vec(t.get("p"), 3), v=_vec(t.get("v"), 3),
                r=_num(t.get("r")), distance_m=_num(t.get("distance_m")), has_measured=measured,
                p_now=_vec(t.get("p_now"), 3), v_now=_vec(t.get("v_now"), 3),
                distance_now_m=_num(t.get("distance_now_m")), predicted=bool(t.get("predicted", False)),
                horizon_s=_num(t.get("horizon_s")))


def _track(t: dict):
    return _msg("Track", id=int(t["id"]), source=str(t.get("source", "")), p=_vec(t.get("p"), 3), v=_vec(t.get("v"), 3),
                r=_num(t.get("r")), label=str(t.get("label") or ""), threat=_num(t.get("threat")),
                ttc_s=_num(t.get("ttc_s")))


def _clusters(c: dict) -> list:
    n = c.get("n_points") or []
    lo, hi, mid = (np.asarray(c.get(k) or [], dtype=float).reshape(-1, 3) for k in ("min", "max", "center"))
    if not len(lo) == len(hi) == len(mid) == len(n):
        raise TickMessageError(f"clusters: {len(mid)} centres, {len(lo)} boxes and {len(n)} point counts")
    return [_msg("Cluster", center=mid[i], box_min=lo[i], box_max=hi[i], n_points=int(n[i])) for i in range(len(n))]


def _box(b: dict):
    return _msg("CameraBox", track_id=int(b["track_id"]), xyxy=_vec(b.get("xyxy"), 4), label=str(b.get("label") or ""),
                score=_num(b.get("score")), mask_px=int(b.get("mask_px") or 0))


def _tree(t: dict):
    return _msg("TreeStatus", status=str(t.get("status", "")),
                nodes=[_msg("TreeNode", depth=int(d), name=str(n), node_type=str(ty), status=str(s))
                       for d, n, ty, s in t.get("nodes") or ()])


def tick_to_msg(record: dict, frame_id: str = convert.ODOM):
    """A tick object → an ``aprebot_msgs/msg/Tick`` of :func:`typestore` (fields a record lacks
    are absent: NaN, "", empty); :class:`TickMessageError` naming the field that does not fit."""
    try:
        t = float(record["t"])
        stamps = record.get("stamps") or {}
        sec, nsec = convert.s_to_stamp(t)
        std = _types()
        header = std["std_msgs/msg/Header"](stamp=std["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                            frame_id=frame_id)
        return _msg("Tick", header=header, t_s=t, odom_stamp_s=_num(stamps.get("odom")),
                    lidar_stamp_s=_num(stamps.get("lidar")), rgbd_stamp_s=_num(stamps.get("rgbd")),
                    skill_before=bool(record.get("skill_before", False)), skill_after=bool(record.get("skill_after", False)),
                    skill_started=str(record.get("skill") or ""),
                    robot=[_robot(record["robot"])] if record.get("robot") else [],
                    decision=_decision(record.get("decision") or {}), command=_vec(record.get("command"), 3),
                    target=[_target(record["target"])] if record.get("target") else [],
                    tracks=[_track(tr) for tr in record.get("tracks") or ()],
                    has_clusters=record.get("clusters") is not None,
                    clusters=_clusters(record["clusters"]) if record.get("clusters") is not None else [],
                    has_camera=record.get("camera") is not None,
                    camera=[_box(b) for b in record.get("camera") or ()],
                    tree=[_tree(record["tree"])] if record.get("tree") else [])
    except TickMessageError as exc:
        raise TickMessageError(f"tick at t={record.get('t')!r}: {exc}") from None
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise TickMessageError(f"tick at t={record.get('t')!r}: {type(exc).__name__}: {exc}") from None


def tick_to_cdr(record: dict) -> bytes:
    """A tick object → the CDR bytes of its ``aprebot_msgs/msg/Tick`` (as rosbag2 and DDS carry it)."""
    msg = tick_to_msg(record)
    try:
        return bytes(typestore().serialize_cdr(msg, TICK_TYPE))
    except Exception as exc:  # rosbags raises struct.error, OverflowError, its own errors on a bad value
        raise TickMessageError(f"tick at t={record.get('t')!r}: cannot serialize: {type(exc).__name__}: {exc}") from None


# ---------------------------------------------------------------- message → tick object

def _opt(x: float) -> float | None:
    x = float(x)
    return None if math.isnan(x) else x


def _list(a) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=float).reshape(-1)]


def _plan_dict(p) -> dict:
    out: dict = {"mode": p.mode}
    for key, value in (("carry_on_m", _opt(p.carry_on_m)), ("bin", None if p.entry_bin < 0 else int(p.entry_bin)),
                       ("commit", None if p.commit < 0 else int(p.commit)), ("choice", p.choice or None),
                       ("clear_m", _opt(p.clear_m)), ("latest_start_s", _opt(p.latest_start_s))):
        if value is not None:
            out[key] = value
    if len(p.candidate_names):
        out["candidates"] = dict(zip(p.candidate_names, _list(p.candidate_clear_m)))
    return out


def _decision_dict(d) -> dict:
    out = {"t": float(d.t_s), "behaviour": d.behaviour, "target_id": int(d.target_id) if d.has_target else None,
           "threat_lidar": float(d.threat_lidar), "threat": float(d.threat), "beta": float(d.beta),
           "yaw_rate": float(d.yaw_rate), "v_cmd": _list(d.v_cmd)}
    if len(d.skill):
        s = d.skill[0]
        out["skill"] = {"name": s.name, "direction": float(s.direction), "intensity": float(s.intensity)}
    if len(d.reflex_plan):
        out["reflex_plan"] = _plan_dict(d.reflex_plan[0])
    return out


def _target_dict(t) -> dict:
    out = {"id": int(t.id), "source": t.source, "p": _list(t.p), "v": _list(t.v), "r": float(t.r),
           "distance_m": float(t.distance_m)}
    if t.has_measured:
        out.update(p_now=_list(t.p_now), v_now=_list(t.v_now), distance_now_m=float(t.distance_now_m),
                   predicted=bool(t.predicted), horizon_s=_opt(t.horizon_s))
    return out


def tick_from_msg(msg) -> dict:
    """An ``aprebot_msgs/msg/Tick`` → the tick object (:func:`aprebot.robot.tick.describe_tick`'s layout)."""
    robot = msg.robot[0] if len(msg.robot) else None
    cl = msg.clusters
    return {
        "t": float(msg.t_s),
        "stamps": {"odom": _opt(msg.odom_stamp_s), "lidar": _opt(msg.lidar_stamp_s), "rgbd": _opt(msg.rgbd_stamp_s)},
        "skill_before": bool(msg.skill_before), "skill_after": bool(msg.skill_after), "skill": msg.skill_started or None,
        "robot": None if robot is None else {"p": _list(robot.p), "v": _list(robot.v), "yaw": float(robot.yaw)},
        "decision": _decision_dict(msg.decision),
        "command": _list(msg.command),
        "target": _target_dict(msg.target[0]) if len(msg.target) else None,
        "tracks": [{"id": int(t.id), "source": t.source, "p": _list(t.p), "v": _list(t.v), "r": float(t.r),
                    "label": t.label, "threat": _opt(t.threat), "ttc_s": _opt(t.ttc_s)} for t in msg.tracks],
        "clusters": None if not msg.has_clusters else {
            "center": [_list(c.center) for c in cl], "min": [_list(c.box_min) for c in cl],
            "max": [_list(c.box_max) for c in cl], "n_points": [int(c.n_points) for c in cl]},
        "camera": None if not msg.has_camera else [
            {"track_id": int(b.track_id), "xyxy": _list(b.xyxy), "label": b.label, "score": float(b.score),
             "mask_px": int(b.mask_px)} for b in msg.camera],
        "tree": {"status": msg.tree[0].status, "nodes": [[int(n.depth), n.name, n.node_type, n.status]
                                                         for n in msg.tree[0].nodes]} if len(msg.tree) else None,
    }


def tick_from_cdr(data) -> dict:
    """CDR bytes of an ``aprebot_msgs/msg/Tick`` → the tick object; :class:`TickMessageError`
    (one line) for bytes that are not one."""
    try:
        msg = typestore().deserialize_cdr(bytes(data), TICK_TYPE)
    except Exception as exc:  # rosbags raises struct.error, IndexError, UnicodeDecodeError, its own errors
        raise TickMessageError(f"{TICK_TYPE}: cannot deserialize {len(data)} bytes: {type(exc).__name__}: "
                               f"{str(exc)[:200]}") from None
    return tick_from_msg(msg)
