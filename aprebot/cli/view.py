"""``aprebot view FILE.mcap``: a recording (``aprebot run --record``) as the live view shows it —
``--png OUT.png`` draws one tick with the project's own plotting (the map, the camera with its
boxes and masks, the timeline; :mod:`aprebot.eval.missions.view_plot`), ``--rrd OUT.rrd`` converts the
whole run into a file the rerun viewer opens (:func:`aprebot.view.rerun_view.recording_to_rrd`)."""

from __future__ import annotations

import math
from pathlib import Path

from aprebot.cli.common import UsageError, clear_errors, require_extras, setup_logging

__all__ = ["add_parser", "HANDLERS"]


def add_parser(sub) -> None:
    p = sub.add_parser("view", help="draw a recording as the live view shows it: one tick as a PNG (--png) or the "
                                    "whole run as a rerun .rrd file (--rrd)")
    p.add_argument("recording", metavar="FILE.mcap", help="a recording of `aprebot run --record`")
    p.add_argument("--png", metavar="OUT.png", help="write the picture of one tick: map, camera, timeline")
    p.add_argument("--t", type=float, metavar="SECONDS", dest="t_s",
                   help="the tick of the picture: the last at or before this robot time (s; default: the tick "
                        "with the highest threat T)")
    p.add_argument("--rrd", metavar="OUT.rrd", help="write the whole run as a rerun recording (needs aprebot[view])")


def _open(path: str):
    from aprebot.record.reader import RecordingError, open_recording

    try:
        rec = open_recording(path)
        ticks = rec.ticks()
    except RecordingError as exc:
        raise UsageError(str(exc)) from None
    if not ticks:
        raise UsageError(f"{path}: no /aprebot/tick messages (only APREBot's own recordings hold the decisions to draw)")
    return rec, ticks


def _frames_at(rec, at: int):
    """The newest LiDAR frame (in W, through its tick's odometry pose) and RGB-D image with its
    masks at or before tick ``at``: what the live view showed then."""
    from aprebot.view.rerun_view import TickFrames, lidar_in_world, world_from_body_of

    cloud = rgb = mask = None
    rig = rec.rig
    for k, (record, got) in enumerate(TickFrames(rec)):
        if k > at:
            break
        if "lidar" in got:
            pose = world_from_body_of(record, got.get("odom"))
            cloud = None if pose is None else lidar_in_world(got["lidar"], pose, rig)
        if "rgbd" in got:
            rgb, mask = got["rgbd"].rgb, got.get("masks")
    return cloud, rgb, mask


@clear_errors("ros")
def cmd_view(args) -> int:
    setup_logging(args)
    if not (args.png or args.rrd):
        raise UsageError("aprebot view: say what to write: --png OUT.png and/or --rrd OUT.rrd")
    if args.t_s is not None and not math.isfinite(args.t_s):
        raise UsageError(f"--t must be a finite time in seconds, found {args.t_s}")
    if args.png:
        require_extras("view --png", "eval")
    if args.rrd:
        require_extras("view --rrd", "view")
    rec, ticks = _open(args.recording)
    if args.png:
        from aprebot.eval.missions.view_plot import highest_threat_index, index_at_time, plot_view
        from aprebot.view.rerun_view import robot_radius_of

        at = highest_threat_index(ticks) if args.t_s is None else index_at_time(ticks, args.t_s)
        cloud, rgb, mask = _frames_at(rec, at)
        meta = rec.meta
        what = " ".join(x for x in (meta.get("scenario", ""), f"seed {meta['seed']}" if meta.get("seed") else "",
                                    f"({meta['method']})" if meta.get("method") else "") if x)
        title = f"{Path(args.recording).name}: {what}" if what else Path(args.recording).name
        out = plot_view(args.png, ticks, at, cloud, rgb, mask, title=title, robot_radius_m=robot_radius_of(meta))
        print(f"wrote {out} (tick {at}, t = {ticks[at]['t']:.2f} s)")
    if args.rrd:
        from aprebot.view.rerun_view import ViewError, recording_to_rrd

        try:
            counts = recording_to_rrd(rec, args.rrd)
        except ViewError as exc:
            raise UsageError(str(exc)) from None
        print(f"wrote {args.rrd}: {counts['ticks']} ticks, {counts['clouds']} LiDAR frames, {counts['images']} images"
              + (f" ({counts['skipped']} messages of no tick skipped)" if counts["skipped"] else ""))
    return 0


HANDLERS = {"view": cmd_view}
