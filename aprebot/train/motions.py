"""``aprebot train motions``: measure the body trajectories of the robot's evasive motions for
the model-predictive reflex (:mod:`aprebot.decision.reflex.motions`, the table's layout).

In the MuJoCo Go2 (the simulator's model, motors' torque–speed limit on, nominal dynamics),
for every entry-state bin — body-frame velocity command (vx, vy) m/s and yaw rate ω rad/s the
robot walks in with — and a few entries per bin (the command jittered, except in the standing
bin, where the robot stands still as it does while it waits; the walk-in time and so the gait
phase random, any heading), the state at the motion's start is saved, and every
candidate motion is played from it: each skill of :data:`aprebot.core.skills.SKILLS` at each
direction (the hop both ways) and intensity, and the walking policy's full-speed step in 8
directions. Every control tick the base's pose in the start frame, and in the base's own
heading frame the box bounding all the body hulls' vertices and their support values in 16
directions (the body's outline as a 16-sided polygon) are recorded. A bin's pose is the mean
over its entries and its box and outline the union (elementwise min/max) over them, widened by
how far the entries' positions spread from the mean, so the table is conservative about where the body may
be; its fall share and mean energy come with it.

Writes ``aprebot/models/motions.npz`` and its cards ``motions.json`` (sha256, command, seed,
what was measured) and ``motions.md``. The same command measures from scratch each time (a few
minutes on two cores); it checkpoints per bin in ``--work`` so an interrupted run resumes.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.model_hash import stamp_model_hash
from aprebot.core.physics import CONTROL_PERIOD_S
from aprebot.core.skills import SKILLS, SkillCommand
from aprebot.decision.reflex.motions import SUPPORT_DIRECTIONS, TABLE_VERSION, builtin_motions_path
from aprebot.train.settings import MotionsSettings

__all__ = ["measure_motions", "candidates"]

LOG = get_logger("aprebot.train.motions")


def candidates(intensities, walk_scale: float = 0.9) -> list[dict]:
    """The motions measured: skills × direction × intensity, then steps in 8 directions at
    ``walk_scale`` of the envelope's speed, the diagonals at 1 m/s (at the envelope's corner,
    (−1, 1) m/s, the walking policy falls)."""
    from aprebot_sim.oracle.primitives import WALK_DIRECTIONS

    out = []
    for skill in SKILLS:
        for direction in ((1.0, -1.0) if skill == "hop" else (1.0,)):
            for a in intensities:
                side = "" if skill != "hop" else ("_left" if direction > 0 else "_right")
                out.append({"name": f"{skill}{side}_i{a:g}", "kind": "skill", "skill": skill,
                            "direction": direction, "intensity": float(a), "v_body": (0.0, 0.0)})
    for name, v in WALK_DIRECTIONS.items():
        scale = min(walk_scale, 1.0 / math.hypot(*v)) if v[0] and v[1] else walk_scale  # diagonals at 1 m/s
        out.append({"name": f"walk_{name}", "kind": "walk", "skill": "", "direction": 0.0, "intensity": 1.0,
                    "v_body": (round(v[0] * scale, 3), round(v[1] * scale, 3))})
    return out


# -- worker side ---------------------------------------------------------------------------------

_RIG: dict = {}


def _rig():
    if not _RIG:
        import mujoco

        from aprebot_sim.world.go2 import Go2, Go2Settings, add_ground, body_hull_vertices, go2_spec
        from aprebot_sim.world.locomotion import Locomotion, LocomotionSettings, WalkingPolicy
        from aprebot_sim.world.skill_player import SkillPlayer

        spec = go2_spec(Go2Settings(body_hulls=False))
        add_ground(spec)
        model = spec.compile()
        data = mujoco.MjData(model)
        go2 = Go2(model)
        hulls = body_hull_vertices()
        bodies = [model.body(name).id for name in hulls]
        _RIG.update(mujoco=mujoco, model=model, data=data, go2=go2,
                    loco=Locomotion(model, go2, LocomotionSettings(), WalkingPolicy()),
                    player=SkillPlayer(model, go2), bodies=np.array(bodies),
                    verts=[np.asarray(v, dtype=float) for v in hulls.values()],
                    state_kind=mujoco.mjtState.mjSTATE_INTEGRATION)
    return _RIG


def _body_points(r) -> np.ndarray:
    """Every hull vertex (n, 3) m in W now."""
    d = r["data"]
    return np.concatenate([d.xpos[b] + v @ d.xmat[b].reshape(3, 3).T for b, v in zip(r["bodies"], r["verts"])])


_LOCO_FIELDS = ("command", "applied_command", "walk_command", "measured_velocity", "filtered_command", "trim")


def _measure_entry(job) -> dict:
    """One entry of one bin: walk in, save the state, play every candidate from it."""
    (vx, vy, w), seed, cands, horizon = job
    r = _rig()
    mj, m, d, go2, loco, player = r["mujoco"], r["model"], r["data"], r["go2"], r["loco"], r["player"]
    rng = np.random.default_rng(seed)
    # the standing bin stands (a robot waiting for a threat is still); the others are jittered
    jitter = (0.0, 0.0, 0.0) if (vx, vy, w) == (0.0, 0.0, 0.0) else (0.1, 0.1, 0.3)
    cmd = tuple(c + rng.uniform(-j, j) for c, j in zip((vx, vy, w), jitter))
    mj.mj_resetData(m, d)
    go2.reset(d, yaw=float(rng.uniform(-math.pi, math.pi)))
    loco.reset()
    player.cancel()
    for _ in range(40):  # stand up
        loco.step(d)
    loco.set_command(*cmd)
    for _ in range(int(round(rng.uniform(0.8, 1.3) / CONTROL_PERIOD_S))):
        loco.step(d)
    size = mj.mj_stateSize(m, r["state_kind"])
    state = np.empty(size)
    mj.mj_getState(m, d, state, r["state_kind"])
    saved = {k: getattr(loco, k).copy() for k in _LOCO_FIELDS}
    saved_action = loco.policy.last_action.copy()
    p0 = go2.base_position(d).copy()
    yaw0 = go2.base_yaw(d)
    c, s = math.cos(yaw0), math.sin(yaw0)
    vw = go2.base_velocity_world(d)
    entry = (c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], float(go2.base_angvel_body(d)[2]))
    rot = np.array([[c, s], [-s, c]])
    boxes, poses, support, fell, energy = [], [], [], [], []
    for cand in cands:
        mj.mj_setState(m, d, state, r["state_kind"])
        mj.mj_forward(m, d)
        for k, v in saved.items():
            getattr(loco, k)[:] = v
        loco.policy.last_action[:] = saved_action
        player.cancel()
        if cand["kind"] == "skill":
            player.start(SkillCommand(cand["skill"], cand["direction"], cand["intensity"]), 0.0)
        else:
            loco.set_command(cand["v_body"][0], cand["v_body"][1], 0.0)
        rows, pose, supports, down, e = [], [], [], False, 0.0
        t = 0.0
        for _ in range(horizon):
            drove = player.drive(d, t, loco, (0.0, 0.0, 0.0))
            mj.mj_step(m, d, nstep=loco.substeps)
            t += CONTROL_PERIOD_S
            e += go2.mechanical_power_w(d) * CONTROL_PERIOD_S if drove or cand["kind"] == "walk" else 0.0
            base = go2.base_position(d)
            yaw = go2.base_yaw(d)
            dxy = rot @ (base[:2] - p0[:2])
            pose.append((dxy[0], dxy[1], math.atan2(math.sin(yaw - yaw0), math.cos(yaw - yaw0))))
            pts = _body_points(r)
            xy = _base_xy(pts, base, yaw)  # once per tick, for the box and the outline
            rows.append(_body_box(pts, xy))
            supports.append(_body_support(xy))
            down = down or bool(go2.fallen(d)[0])
        player.cancel()
        poses.append(pose)
        boxes.append(rows)
        support.append(supports)
        fell.append(down)
        energy.append(e)
    mj.mj_setState(m, d, state, r["state_kind"])
    mj.mj_forward(m, d)
    pts = _body_points(r)
    xy = _base_xy(pts, go2.base_position(d), yaw0)
    stand = _body_box(pts, xy)
    return {"entry": entry, "box": np.array(boxes), "pose": np.array(poses), "support": np.array(support),
            "fell": fell, "energy": energy, "stand": stand,
            "stand_support": _body_support(xy)}


def _base_xy(points: np.ndarray, base: np.ndarray, yaw: float) -> np.ndarray:
    """``points`` (n, 3) W as (x, y) (n, 2) m relative to the base ``base`` (3,) W, in its
    heading frame at ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    ex, ey = points[:, 0] - base[0], points[:, 1] - base[1]
    return np.stack([c * ex + s * ey, -s * ex + c * ey], axis=1)


def _body_support(xy: np.ndarray) -> np.ndarray:
    """The body's support values (D,) m from its base-frame (x, y) ``xy`` (:func:`_base_xy`): for
    each direction u_k of :data:`aprebot.decision.reflex.motions.SUPPORT_DIRECTIONS`, max of xy·u_k."""
    return (xy @ SUPPORT_DIRECTIONS.T).max(axis=0)


def _body_box(points: np.ndarray, xy: np.ndarray) -> tuple:
    """The box (x_min, x_max, y_min, y_max, z_min, z_max) m bounding ``points`` (n, 3) W, from
    their base-frame (x, y) ``xy`` (:func:`_base_xy`); z above the floor."""
    return (xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max(), points[:, 2].min(), points[:, 2].max())


def measure_motions(cfg: MotionsSettings, *, work_dir: Path, out_path: Path | None = None,
                    command: str = "aprebot train motions", progress=None) -> dict:
    """Measure the table (see the module's doc); returns what the card holds."""
    from multiprocessing import get_context

    from aprebot.robot.skill_tables import skill_params_path

    work_dir.mkdir(parents=True, exist_ok=True)
    cands = candidates(cfg.intensities)
    bins = [(vx, vy, w) for vx in cfg.vx_m_s for vy in cfg.vy_m_s for w in cfg.yaw_rate_rad_s]
    ident = {"config": asdict(cfg), "candidates": [c["name"] for c in cands],
             "skills_sha256": _sha(skill_params_path())}
    ident = json.loads(json.dumps(ident))  # as the checkpoint holds it (tuples read back as lists)
    state_path = work_dir / "state.json"
    done: dict = {}
    if state_path.is_file():
        old = json.loads(state_path.read_text())
        if old.get("ident") == ident:
            done = old.get("bins", {})
        else:
            LOG.warning("motions_state_changed", path=str(state_path), action="measuring afresh")
    t0 = time.time()
    reused = len(done)  # bins a checkpoint already holds
    jobs = [((b, cfg.seed * 1_000_003 + 7919 * i + e, cands, cfg.horizon_ticks), i)
            for i, b in enumerate(bins) if str(i) not in done for e in range(cfg.entries)]
    pool = get_context("spawn").Pool(cfg.workers) if cfg.workers > 1 and jobs else None
    try:
        results = pool.imap(_measure_entry, [j for j, _ in jobs]) if pool else map(_measure_entry, [j for j, _ in jobs])
        per_bin: dict[int, list] = {}
        for (job, i), res in zip(jobs, results):
            per_bin.setdefault(i, []).append(res)
            if len(per_bin[i]) == cfg.entries:
                got = per_bin.pop(i)
                pose = np.stack([g["pose"] for g in got])  # (E, C, T, 3)
                mean = pose.mean(axis=0)
                spread = np.abs(pose[..., :2] - mean[None, ..., :2]).max(axis=0)  # (C, T, 2)
                box = _union([g["box"] for g in got])
                grow = np.sqrt((spread ** 2).sum(axis=-1))[..., None]  # (C, T, 1): the entries' spread, m
                sup = np.max(np.stack([g["support"] for g in got]), axis=0) + grow
                box[..., 0] -= spread[..., 0]
                box[..., 1] += spread[..., 0]
                box[..., 2] -= spread[..., 1]
                box[..., 3] += spread[..., 1]
                done[str(i)] = {"entry": np.mean([g["entry"] for g in got], axis=0).tolist(),
                                "box": box.round(4).tolist(), "pose": mean.round(4).tolist(),
                                "support": sup.round(4).tolist(),
                                "stand_support": np.max([g["stand_support"] for g in got], axis=0).tolist(),
                                "fell": np.mean([g["fell"] for g in got], axis=0).tolist(),
                                "energy": np.mean([g["energy"] for g in got], axis=0).tolist(),
                                "stand": np.mean([g["stand"] for g in got], axis=0).tolist()}
                state_path.write_text(json.dumps({"ident": ident, "bins": done}))
                if progress:
                    progress(len(done), len(bins), time.time() - t0)
    finally:
        if pool:
            pool.close()
            pool.join()
    order = [done[str(i)] for i in range(len(bins))]
    from aprebot.robot.skill_tables import plan_skill

    durations = [plan_skill(SkillCommand(c["skill"], c["direction"], c["intensity"])).duration_s
                 if c["kind"] == "skill" else cfg.horizon_ticks * CONTROL_PERIOD_S for c in cands]
    arrays = {
        "version": np.array(TABLE_VERSION),
        "names": np.array([c["name"] for c in cands]),
        "kinds": np.array([c["kind"] for c in cands]),
        "skill": np.array([c["skill"] for c in cands]),
        "direction": np.array([c["direction"] for c in cands]),
        "intensity": np.array([c["intensity"] for c in cands]),
        "v_body": np.array([c["v_body"] for c in cands], dtype=float),
        "bins": np.array([o["entry"] for o in order], dtype=float),
        "box": np.transpose(np.array([o["box"] for o in order], dtype=np.float32), (1, 0, 2, 3)),
        "pose": np.transpose(np.array([o["pose"] for o in order], dtype=np.float32), (1, 0, 2, 3)),
        "support": np.transpose(np.array([o["support"] for o in order], dtype=np.float32), (1, 0, 2, 3)),
        "stand_support": np.mean([o["stand_support"] for o in order], axis=0),
        "fell": np.array([o["fell"] for o in order], dtype=float).T,
        "energy_j": np.array([o["energy"] for o in order], dtype=float).T,
        "duration_s": np.array(durations, dtype=float),
        "stand_box": np.mean([o["stand"] for o in order], axis=0),
        "dt_s": np.array(CONTROL_PERIOD_S),
    }
    path = out_path or builtin_motions_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    wall = time.time() - t0
    card = {"model": path.name, "command": command, "seed": cfg.seed, "config": asdict(cfg),
            "skills_sha256": ident["skills_sha256"], "wall_s": round(wall, 1), "bins": len(bins),
            "bins_measured": len(bins) - reused,
            "candidates": [c["name"] for c in cands],
            "fall_share_by_candidate": {c["name"]: round(float(arrays["fell"][k].mean()), 3) for k, c in enumerate(cands)},
            "energy_j_by_candidate": {c["name"]: round(float(arrays["energy_j"][k].mean()), 1)
                                      for k, c in enumerate(cands)}}
    path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
    _write_md(path.with_suffix(".md"), card)
    card["sha256"] = stamp_model_hash(path)  # into motions.json and motions.md
    return card


def _union(boxes) -> np.ndarray:
    """The elementwise union of boxes (..., 6) = (x_min, x_max, y_min, y_max, z_min, z_max)."""
    stack = np.stack(boxes)
    out = np.empty(stack.shape[1:])
    out[..., 0::2] = stack[..., 0::2].min(axis=0)
    out[..., 1::2] = stack[..., 1::2].max(axis=0)
    return out


def _sha(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path.is_file() else ""


def _write_md(path: Path, card: dict) -> None:
    rows = "\n".join(f"| {n} | {card['fall_share_by_candidate'][n]} | {card['energy_j_by_candidate'][n]} |"
                     for n in card["candidates"])
    cfg = card["config"]
    path.write_text(f"""# Motion table (body trajectories of the evasive motions)

- Made by: `{card['command']}` (seed {card['seed']}), {card['wall_s'] / 60:.1f} min on this machine, from the skill
  tables of `skills.json` (sha256 {card['skills_sha256']}…).
- Measured in the MuJoCo Go2 (nominal dynamics, motors' torque–speed limit on) from {card['bins']} entry bins
  (vx {list(cfg['vx_m_s'])} m/s × vy {list(cfg['vy_m_s'])} m/s × yaw rate {list(cfg['yaw_rate_rad_s'])} rad/s,
  {cfg['entries']} entries each: the command jittered except in the standing bin, random gait phase and heading),
  {cfg['horizon_ticks']} control ticks after each start. Per tick the base pose in the start frame and, in the base's
  heading frame, the box bounding every body-hull vertex and the hull's outline (support values in 16 directions); a
  bin's pose is the mean over its entries, its box and outline the union widened by their spread.
- Read by the `planned` reflex (`aprebot/decision/reflex/planner.py`).

| motion | fall share (all bins) | energy J (mean) |
|---|---|---|
{rows}
""")
