"""``aprebot bench record``: what ``--record`` costs and what replay gives, measured in one run.

On one scenario and seed, on one core: the closed-loop mission (sensors and full perception on)
without recording — the reference — and with ``run.mcap`` recorded in each asked compression,
alternated ``repeats`` times so that machine noise hits both alike. For each: the mission's
real-time factor, its ratio to the reference's, the recorder's own wall time per tick, and the
file's size per simulated minute. With ``view``, the rerun live view (saved to an ``.rrd``) is
measured the same way; with ``foxglove``, the live Foxglove server (``--foxglove``) with one
WebSocket client on this machine subscribed to every channel (``websockets``, in a process of its
own, off the benchmark's core), so that every tick is converted and sent: the tap's time in the
loop, its converter thread's, and the ticks it served or dropped. Then the lz4 recording is replayed (``aprebot replay``: the same perception and
tree, offline) and its speed is given as × real time, with whether the decisions matched the live
run's tick for tick.
"""

from __future__ import annotations

import statistics
import tempfile
from pathlib import Path

from aprebot.eval.bench.tick import pin_one_core

__all__ = ["bench_record", "format_bench_record"]


#: The subscriber's program: a Foxglove WebSocket client (websockets) subscribed to every channel
#: advertised, on every core (not the benchmark's one); prints "subscribed", then, when the server
#: closes, its counts as JSON.
_SUBSCRIBER = r"""
import json, os, sys
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, range(os.cpu_count() or 1))
n = size = 0
with connect(sys.argv[1], subprotocols=sys.argv[2:], max_size=None, open_timeout=10) as ws:
    try:
        for msg in ws:
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    subs = [{"id": i, "channelId": ch["id"]} for i, ch in enumerate(op["channels"], 1)]
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    print("subscribed", flush=True)
            elif msg[:1] == b"\x01":
                n += 1
                size += len(msg)
    except ConnectionClosed:
        pass
print(json.dumps({"messages": n, "bytes": size}), flush=True)
"""


class _Subscriber:
    """A Foxglove WebSocket client in a process of its own, on every core (its work is not the
    tap's), subscribed to every channel ``url`` advertises; :meth:`close` (after the server
    stopped) gives the messages and bytes it received."""

    def __init__(self, url: str, timeout_s: float = 20.0):
        import subprocess
        import sys

        from aprebot.view.foxglove_live import SUBPROTOCOLS

        self.proc = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, url, *SUBPROTOCOLS], stdout=subprocess.PIPE,
                                     text=True)
        self.messages = self.bytes = 0
        line = _readline(self.proc.stdout, timeout_s)
        if line.strip() != "subscribed":
            self.proc.kill()
            raise RuntimeError(f"{url}: the subscriber did not subscribe in {timeout_s:g} s ({line.strip()[:200]!r})")

    def close(self) -> None:
        import json

        try:
            out, _ = self.proc.communicate(timeout=30)
            counts = json.loads(out.strip().splitlines()[-1])
            self.messages, self.bytes = counts["messages"], counts["bytes"]
        except Exception:  # noqa: BLE001 — the counts are a side figure
            self.proc.kill()


def _readline(stream, timeout_s: float) -> str:
    import threading

    got: list[str] = []
    t = threading.Thread(target=lambda: got.append(stream.readline()), daemon=True)
    t.start()
    t.join(timeout_s)
    return got[0] if got else ""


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
                 compressions=("lz4",), repeats: int = 2, view: bool = False, foxglove: bool = False) -> dict:
    import dataclasses

    from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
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
            extra = (("view",) if view else ()) + (("foxglove",) if foxglove else ())
            for comp in ("none-reference",) + tuple(compressions) + extra:
                out = tmp / f"{comp}-{rep}"
                recorders, views, lives = [], [], []

                def taps(robot, rig, cfg, comp=comp, out=out):
                    if comp == "none-reference":
                        return []
                    if comp == "view":  # the live view, saved to an .rrd (no viewer to spawn here)
                        from aprebot.view.rerun_view import RerunView

                        t = _Timed(RerunView(cfg, rig, spawn=False, path=out / "view.rrd"))
                        views.append(t)
                        return [t]
                    if comp == "foxglove":  # the live server on a free port, one client subscribed to all
                        from aprebot.view.foxglove_live import FoxgloveLive

                        live = FoxgloveLive(rig, port=0)
                        lives.append((live, _Subscriber(live.url)))
                        return [live]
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
                for live, client in lives:
                    client.close()
                    rec_ms.setdefault("foxglove", []).append(
                        (1e3 * live.wall_s / max(1, live.ticks), 1e3 * live.writer_s / max(1, live.served),
                         live.served, live.dropped, live.ticks, client.messages, client.bytes))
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
        rows_fox = None
        if foxglove:
            got = rec_ms["foxglove"]
            rtf = statistics.median(runs["foxglove"])
            rows_fox = {"rtf": round(rtf, 3), "ratio_to_reference": round(rtf / ref, 3),
                        "loop_ms_per_tick": round(statistics.median(g[0] for g in got), 3),
                        "thread_ms_per_tick": round(statistics.median(g[1] for g in got), 3),
                        "ticks": got[-1][4], "served": got[-1][2], "dropped": got[-1][3],
                        "client_messages": got[-1][5], "client_mb_per_min": round(got[-1][6] / 1e6 * 60.0 / seconds, 1)}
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
            **({"view": rows_view} if view else {}), **({"foxglove": rows_fox} if foxglove else {})}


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
    if r.get("foxglove"):
        v = r["foxglove"]
        lines.append(f"  --foxglove (one client subscribed to every channel): real-time factor {v['rtf']:.2f} = "
                     f"{v['ratio_to_reference']:.2f}x the reference; {v['loop_ms_per_tick']:.2f} ms/tick in the loop + "
                     f"{v['thread_ms_per_tick']:.2f} ms/tick in its converter thread; {v['served']} of {v['ticks']} "
                     f"ticks served, {v['dropped']} dropped; {v['client_mb_per_min']:.0f} MB per simulated minute sent")
    if r["replay"]:
        p = r["replay"]
        lines.append(f"  replay ({p['compression']} file): {p['speed_x_realtime']:.2f}x real time, {p['ticks']} ticks, "
                     f"{p['decisions_differ']} decisions differing from the live run")
    return "\n".join(lines)
