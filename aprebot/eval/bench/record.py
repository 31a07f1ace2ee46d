"""``aprebot bench record``: what ``--record`` costs and what replay gives, measured in one run.

On one scenario and seed, on one core: the closed-loop mission (sensors and full perception on)
without recording — the reference — and with ``run.mcap`` recorded in each asked compression,
alternated ``repeats`` times so that machine noise hits both alike. For each: the mission's
real-time factor, its ratio to the reference's, the recorder's own wall time per tick, and the
file's size per simulated minute. Then the lz4 recording is replayed (``aprebot replay``: the same
perception and tree, offline) and its speed is given as × real time, with whether the decisions
matched the live run's tick for tick.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from aprebot.eval.bench.tick import pin_one_core

__all__ = ["bench_record", "format_bench_record"]


class _Timed:
    """A tap wrapped to count the control loop's time in it (s of wall clock)."""

    def __init__(self, tap):
        self.tap, self.wall_s, self.ticks = tap, 0.0, 0

    def __enter__(self):
        self.tap.__enter__()
        return self

    def __exit__(self, *exc):
        return self.tap.__exit__(*exc)

    def on_mission_tick(self, tick) -> None:
        import time

        a = time.perf_counter()
        self.tap.on_mission_tick(tick)
        self.wall_s += time.perf_counter() - a
        self.ticks += 1


def bench_record(config, tree: str, *, scenario: str = "front_human", seed: int = 0, seconds: float = 8.0,
                 compressions=("lz4",), repeats: int = 2, view: bool = False) -> dict:
    import dataclasses

    from aprebot.eval.trial import TrialOptions, load_trial, run_trial
    from aprebot.record.reader import open_recording
    from aprebot.record.replay import recorded_setup, replay_recording
    from aprebot.record.writer import McapRecorder, run_meta

    core = pin_one_core()
    trial = dataclasses.replace(load_trial(scenario, None, seed), duration_s=float(seconds))
    runs: dict[str, list] = {"none": []}
    sizes, rec_ms = {}, {}
    with tempfile.TemporaryDirectory(prefix="aprebot-bench-record-") as tmp:
        tmp = Path(tmp)
        for rep in range(repeats):
            for comp in ("none-reference",) + tuple(compressions) + (("view",) if view else ()):
                out = tmp / f"{comp}-{rep}"
                recorders, views = [], []

                def taps(robot, rig, cfg, comp=comp, out=out):
                    if comp == "none-reference":
                        return []
                    if comp == "view":  # the live view, saved to an .rrd (no viewer to spawn here)
                        from aprebot.view.rerun_view import RerunView

                        t = _Timed(RerunView(cfg, rig, spawn=False, path=out / "view.rrd"))
                        views.append(t)
                        return [t]
                    r = McapRecorder(out / "run.mcap", rig, compression=comp,
                                     meta=run_meta(cfg, tree, "aprebot", "lidar+camera", robot.control_period_s,
                                                   scenario=scenario, seed=seed, source="simulator"))
                    recorders.append(r)
                    return [r]

                m = run_trial(trial, config, TrialOptions(tree=tree, out_dir=str(out), plot=False, taps=taps))
                key = "none" if comp == "none-reference" else comp
                runs.setdefault(key, []).append(m["rtf"])
                if views:
                    rec_ms.setdefault("view", []).append(1e3 * views[0].wall_s / max(1, views[0].ticks))
                if recorders:
                    r = recorders[0]
                    sizes[comp] = (out / "run.mcap").stat().st_size
                    rec_ms.setdefault(comp, []).append((1e3 * r.wall_s / max(1, r.ticks),
                                                        1e3 * r.writer_s / max(1, r.ticks)))
        ref = statistics.median(runs["none"])
        rows = {}
        for comp in compressions:
            rtf = statistics.median(runs[comp])
            rows[comp] = {"rtf": round(rtf, 3), "ratio_to_reference": round(rtf / ref, 3),
                          "loop_ms_per_tick": round(statistics.median(a for a, _ in rec_ms[comp]), 3),
                          "writer_ms_per_tick": round(statistics.median(b for _, b in rec_ms[comp]), 3),
                          "mb_per_min": round(sizes[comp] / 1e6 * 60.0 / seconds, 1)}
        if view:
            rtf = statistics.median(runs["view"])
            rows_view = {"rtf": round(rtf, 3), "ratio_to_reference": round(rtf / ref, 3),
                         "loop_ms_per_tick": round(statistics.median(rec_ms["view"]), 3)}
        replay = None
        if compressions:
            comp = compressions[0]
            rec = open_recording(tmp / f"{comp}-0" / "run.mcap")
            cfg, rtree = recorded_setup(rec, tmp / "replay")
            s = replay_recording(rec, tmp / "replay", cfg, rtree, method="aprebot", perception="lidar+camera")
            replay = {"compression": comp, "speed_x_realtime": s["speed_x_realtime"],
                      "ticks": s["ticks"], "decisions_differ": s["decisions"]["differ"]}
    return {"scenario": scenario, "seed": seed, "seconds": seconds, "core": core, "repeats": repeats,
            "rtf_reference": round(ref, 3), "recorded": rows, "replay": replay,
            **({"view": rows_view} if view else {})}


def format_bench_record(r: dict) -> str:
    lines = [f"bench record: {r['scenario']} seed {r['seed']}, {r['seconds']} s simulated, {r['repeats']} repeats "
             f"alternated, core {r['core']}",
             f"  without --record (reference): real-time factor {r['rtf_reference']:.2f}"]
    for comp, row in r["recorded"].items():
        lines.append(f"  --record ({comp}): real-time factor {row['rtf']:.2f} = {row['ratio_to_reference']:.2f}x the "
                     f"reference; recorder {row['loop_ms_per_tick']:.2f} ms/tick in the loop + {row['writer_ms_per_tick']:.2f} "
                     f"ms/tick in its writer thread; {row['mb_per_min']:.0f} MB per simulated minute")
    if r.get("view"):
        v = r["view"]
        lines.append(f"  --view FILE.rrd: real-time factor {v['rtf']:.2f} = {v['ratio_to_reference']:.2f}x the reference; "
                     f"{v['loop_ms_per_tick']:.2f} ms/tick in the loop")
    if r["replay"]:
        p = r["replay"]
        lines.append(f"  replay ({p['compression']} file): {p['speed_x_realtime']:.2f}x real time, {p['ticks']} ticks, "
                     f"{p['decisions_differ']} decisions differing from the live run")
    return "\n".join(lines)
