"""Recordings: ``aprebot replay FILE.mcap`` (perception and the tree offline on a recording) and
``aprebot calib check FILE.mcap`` (LiDAR–camera extrinsic and clock checks). Both need
``aprebot[ros]``; neither needs the simulator."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from aprebot.cli.common import UsageError, add_config_args, require_extras, setup_logging
from aprebot.record.topics import SENSOR_TOPICS

__all__ = ["add_parser", "HANDLERS"]


def _add_topics(p) -> None:
    p.add_argument("--topic", action="append", default=[], metavar="ROLE=TOPIC",
                   help="read ROLE from TOPIC, for bags recorded with other names (defaults: "
                        + ", ".join(f"{role}={topic}" for role, topic in SENSOR_TOPICS.items()) + ")")


def add_parser(sub) -> None:
    rp = sub.add_parser("replay", help="run perception and the tree offline on a recording (run.mcap, a rosbag2 "
                                       "folder or a ROS 1 .bag) and write log.jsonl as `aprebot run` does")
    rp.add_argument("recording", metavar="FILE", help="run.mcap from `aprebot run --record`, or a real bag")
    rp.add_argument("--out", metavar="DIR", help="output folder (default: replay-<name> beside the recording)")
    rp.add_argument("--tree", metavar="FILE", help="tree to run (default: the recorded one)")
    rp.add_argument("--method", metavar="NAME", help="controller (default: the recorded one, else aprebot)")
    rp.add_argument("--perception", metavar="MODE", help="perception mode (default: the recorded one)")
    _add_topics(rp)
    rp.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    add_config_args(rp)

    cal = sub.add_parser("calib", help="calibration checks from a recording")
    csub = cal.add_subparsers(dest="calib_command", required=True, metavar="CHECK")
    ck = csub.add_parser("check", help="how well LiDAR points on people and balls land in their camera boxes, and "
                                       "the LiDAR–camera time offset that aligns them best")
    ck.add_argument("recording", metavar="FILE")
    ck.add_argument("--max-offset-s", type=float, default=0.2, metavar="S",
                    help="search the time offset within ±S s (default 0.2)")
    _add_topics(ck)
    ck.add_argument("--json", action="store_true")
    add_config_args(ck)


def _topics(args) -> dict[str, str]:
    out = {}
    for item in args.topic:
        role, sep, topic = item.partition("=")
        if not sep or role not in SENSOR_TOPICS or not topic:
            raise UsageError(f"--topic {item!r}: expected ROLE=TOPIC with ROLE one of {', '.join(SENSOR_TOPICS)}")
        out[role] = topic
    return out


def _open(args):
    require_extras(args.command, "ros")
    from aprebot.record.reader import RecordingError, open_recording

    try:
        return open_recording(args.recording, _topics(args))
    except RecordingError as exc:
        raise UsageError(str(exc)) from None


def cmd_replay(args) -> int:
    from aprebot.cli.common import load_cfg
    from aprebot.methods import MethodError
    from aprebot.perception.base import PerceptionModeError
    from aprebot.perception.camera.detector import DetectorError
    from aprebot.record.reader import RecordingError
    from aprebot.record.replay import ReplayError, recorded_setup, replay_recording
    from aprebot.eval.missions.trial import progress_line

    rec = _open(args)
    setup_logging(args, load_cfg(args))
    src = Path(args.recording)
    out = Path(args.out) if args.out else src.parent / f"replay-{src.stem}"
    if args.tree and not Path(args.tree).is_file():
        raise UsageError(f"--tree {args.tree}: no such file")
    cfg, tree = recorded_setup(rec, out, config_files=args.config, sets=args.sets, tree=args.tree)
    if tree is None:
        from aprebot.cli.common import default_tree

        tree = default_tree(None)
    method = args.method or rec.meta.get("method") or "aprebot"
    perception = args.perception or rec.meta.get("perception") or None
    print(f"replaying {src} ({rec.kind}): method {method}, perception {perception or 'default'}, "
          f"tree {Path(tree).name}", file=sys.stderr)
    try:
        summary = replay_recording(rec, out, cfg, tree, method=method, perception=perception,
                                   progress=progress_line())
    except (ReplayError, RecordingError, MethodError, PerceptionModeError, DetectorError) as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"replayed {summary['ticks']} ticks ({summary['robot_s']} s) in {summary['wall_s']} s: "
          f"{summary['speed_x_realtime']}x real time; frames {summary['frames']}")
    if summary["problems"]:
        print("skipped (counted): " + ", ".join(f"{k} {v}" for k, v in summary["problems"].items()))
    if summary.get("damaged"):
        print(f"the recording is damaged: {summary['problems'].get('corrupt_chunk', 0)} chunk(s) and "
              f"{summary['problems'].get('corrupt', 0)} other region(s) could not be read and were skipped; "
              "the ticks in them are missing from the replay")
    dec = summary.get("decisions")
    if dec:
        same = dec["compared"] - dec["differ"]
        print(f"decisions: {same}/{dec['compared']} ticks identical to the recording"
              + ("" if not dec["differ"] else f"; first difference at t={dec['first_difference']['t']}"))
    print(f"wrote {out}/: log.jsonl, perception.jsonl")
    return 0


def cmd_calib(args) -> int:
    from aprebot.cli.common import load_cfg
    from aprebot.core.frames import rig_from_config
    from aprebot.record.calib import calib_check, format_calib

    rec = _open(args)
    cfg = load_cfg(args)
    setup_logging(args, cfg)
    if not (args.max_offset_s >= 0 and args.max_offset_s <= 2):
        raise UsageError(f"--max-offset-s must be within 0..2 s, found {args.max_offset_s}")
    from aprebot.record.reader import RecordingError

    try:
        report = calib_check(rec, rec.rig_with(rig_from_config(cfg)), max_offset_s=args.max_offset_s)
    except RecordingError as exc:  # a bag that rosbags stops reading part-way
        raise UsageError(str(exc)) from None
    print(json.dumps(report) if args.json else format_calib(report))
    return 0 if report.get("pairs") else 1


HANDLERS = {"replay": cmd_replay, "calib": cmd_calib}
