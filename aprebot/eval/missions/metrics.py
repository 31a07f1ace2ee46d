"""The paper's evaluation metrics (Sec. V-A, docs/design.md §5) on ground truth, in pure numpy.

One trial is a :class:`TrialRecord` (arrays per control tick, world frame W, SI units) that the
simulator or a real-robot logger fills. :func:`compute_metrics` turns it into a JSON-safe dict
(success, collision, fall, d_min, body clearance, TNL, E, ...); :func:`summarize` aggregates a
campaign (ASR, mean ± std over successful trials, ASR per approach direction and per scenario)
and :func:`format_summary` prints it as a small table.

Two distances: ``d_min_m`` is the paper's min_t(‖p_o − p_r‖ − R_s), centre distances less the
combined safety radius R_s = r_o + R_robot (R_robot = ``robot.radius_m``, a circle around the
base; it can be negative while nothing touches), and ``clearance_m`` the smallest distance from
an obstacle's surface to the robot's real-size body (the simulator's convex hulls of the Go2's
visual meshes), ≥ 0 on every trial without contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from aprebot.core.messages import DIRECTIONS  # re-exported: approach directions in report order

__all__ = [
    "TrialRecord",
    "TRIGGER_BEHAVIOURS",
    "METRIC_KEYS",
    "DIRECTIONS",
    "safety_gap_m",
    "closest_approach",
    "compute_metrics",
    "summarize",
    "summarize_feasibility",
    "format_feasibility",
    "format_trial",
    "format_summary",
    "json_safe",
]

#: The keys of :func:`compute_metrics`, in order.
METRIC_KEYS = (
    "success",
    "collision",
    "fell",
    "recovered",
    "d_min_m",
    "clearance_m",
    "tnl",
    "late_trigger",
    "energy_j",
    "t_trig_s",
    "t_closest_s",
    "t_recover_s",
    "ttc_trig_s",
    "direction",
    "scenario",
    "seed",
)

_TOL_S = 1e-9  # slack on time comparisons (ticks at 0.1·k s are not exact in floating point)


@dataclass
class TrialRecord:
    """Ground truth of one trial, one row per control tick k = 0..K−1 (W frame, z up).

    Arrays (coerced to numpy and validated on construction; a wrong shape, a non-finite value or
    a non-increasing clock raises ValueError naming the field):

    - ``t_s`` (K,) s, strictly increasing; tick k's state is sampled at ``t_s[k]``.
    - ``robot_p`` (K, 3) m and ``robot_v`` (K, 3) m/s: base position and velocity; ``robot_yaw``
      (K,) rad, counter-clockwise positive.
    - ``obstacle_closest`` (K, M, 3) m: for each obstacle, the point of its core axis nearest to
      the robot base at that tick (the centre of a ball, a point on a person's or stick's axis);
      ``obstacle_v`` (K, M, 3) m/s its velocity; ``obstacle_radius_m`` (M,) the core radius
      around that axis; ``obstacle_dynamic`` (M,) bool (False for static clutter).
    - ``contact`` (K, M) bool: any physical robot–obstacle contact during control period k,
      [t_s[k], t_s[k+1]).
    - ``fallen`` (K,) bool: the robot is down (simulator's fall detector) by the end of control
      period k (the fall that ends a mission is in its last row).
    - ``energy_increment_j`` (K,) J, ≥ 0: Σ|τ·q̇|·dt over the physics substeps of control period k,
      i.e. the work done over [t_s[k], t_s[k+1]) after tick k's command was applied.
    - ``behaviour`` (K,) str: the controller's dominant behaviour at tick k
      (scan / track / retreat / reorient / reflex, see ``aprebot.core.messages.BEHAVIOURS``).
    - ``body_clearance_m`` (K, M) m, optional (None: not measured): the smallest distance from
      each obstacle's surface to the robot's real-size body at tick k (0 when they touch),
      clipped at whatever range the recorder measures up to (the simulator: 2 m,
      ``aprebot_sim.world.scene.CLEARANCE_RANGE_M``).

    Scalars: ``robot_radius_m`` (m, the robot's safety radius R_robot), ``primary`` (index of the
    main threat obstacle, or None when the trial has none), ``direction`` (approach direction
    label, e.g. 'front'), ``scenario`` (name) and ``seed`` (int or None).
    """

    t_s: np.ndarray
    robot_p: np.ndarray
    robot_v: np.ndarray
    robot_yaw: np.ndarray
    obstacle_closest: np.ndarray
    obstacle_v: np.ndarray
    obstacle_radius_m: np.ndarray
    obstacle_dynamic: np.ndarray
    contact: np.ndarray
    fallen: np.ndarray
    energy_increment_j: np.ndarray
    behaviour: list[str]
    robot_radius_m: float
    primary: int | None
    direction: str
    scenario: str
    seed: int | None
    body_clearance_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = _floats("t_s", self.t_s, 1)
        k = t.shape[0]
        if k < 1:
            raise ValueError("t_s: a trial needs at least one tick, found 0")
        if k > 1 and not np.all(np.diff(t) > 0.0):
            bad = int(np.argmax(np.diff(t) <= 0.0)) + 1
            raise ValueError(f"t_s: must be strictly increasing, t_s[{bad}] = {t[bad]} after {t[bad - 1]}")
        self.t_s = t
        self.robot_p = _floats("robot_p", self.robot_p, 2, (k, 3))
        self.robot_v = _floats("robot_v", self.robot_v, 2, (k, 3))
        self.robot_yaw = _floats("robot_yaw", self.robot_yaw, 1, (k,))
        self.obstacle_radius_m = _floats("obstacle_radius_m", self.obstacle_radius_m, 1)
        m = self.obstacle_radius_m.shape[0]
        if np.any(self.obstacle_radius_m < 0.0):
            raise ValueError("obstacle_radius_m: radii must be >= 0 m")
        self.obstacle_closest = _floats("obstacle_closest", self.obstacle_closest, 3, (k, m, 3))
        self.obstacle_v = _floats("obstacle_v", self.obstacle_v, 3, (k, m, 3))
        self.obstacle_dynamic = _bools("obstacle_dynamic", self.obstacle_dynamic, (m,))
        self.contact = _bools("contact", self.contact, (k, m))
        self.fallen = _bools("fallen", self.fallen, (k,))
        self.energy_increment_j = _floats("energy_increment_j", self.energy_increment_j, 1, (k,))
        if self.body_clearance_m is not None:
            self.body_clearance_m = _floats("body_clearance_m", self.body_clearance_m, 2, (k, m))
            if np.any(self.body_clearance_m < 0.0):
                raise ValueError("body_clearance_m: distances must be >= 0 m (0 is touching)")
        if np.any(self.energy_increment_j < 0.0):
            raise ValueError("energy_increment_j: increments are sums of |τ·q̇|·dt and must be >= 0 J")
        beh = list(self.behaviour)
        if len(beh) != k:
            raise ValueError(f"behaviour: expected {k} labels (one per tick), found {len(beh)}")
        if not all(isinstance(b, str) for b in beh):
            raise ValueError("behaviour: every label must be a str")
        self.behaviour = beh
        r = float(self.robot_radius_m)
        if not math.isfinite(r) or r < 0.0:
            raise ValueError(f"robot_radius_m: expected a finite radius >= 0 m, found {self.robot_radius_m!r}")
        self.robot_radius_m = r
        if self.primary is not None:
            if isinstance(self.primary, (bool, np.bool_)) or int(self.primary) != self.primary:
                raise ValueError(f"primary: expected an obstacle index or None, found {self.primary!r}")
            if not 0 <= int(self.primary) < m:
                raise ValueError(f"primary: index {self.primary} out of range for {m} obstacles")
            self.primary = int(self.primary)
        if not isinstance(self.direction, str) or not isinstance(self.scenario, str):
            raise ValueError("direction and scenario must be str")
        if self.seed is not None:
            if isinstance(self.seed, (bool, np.bool_)) or int(self.seed) != self.seed:
                raise ValueError(f"seed: expected an int or None, found {self.seed!r}")
            self.seed = int(self.seed)

    @property
    def n_ticks(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def n_obstacles(self) -> int:
        return int(self.obstacle_radius_m.shape[0])

    def save_npz(self, path: str | Path) -> Path:
        """Write the record to a compressed ``.npz`` (read back with :meth:`load_npz`)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data["behaviour"] = np.asarray(self.behaviour, dtype=str)
        for name in ("primary", "seed"):
            data[name] = np.asarray(-1 if data[name] is None else data[name], dtype=np.int64)
        data["has_primary"], data["has_seed"] = self.primary is not None, self.seed is not None
        if self.body_clearance_m is None:
            del data["body_clearance_m"]
        np.savez_compressed(path, **data)
        return path

    @classmethod
    def load_npz(cls, path: str | Path) -> "TrialRecord":
        with np.load(Path(path), allow_pickle=False) as z:
            kw = {f.name: z[f.name] for f in fields(cls) if f.name in z.files}
            kw["behaviour"] = [str(b) for b in kw["behaviour"].tolist()]
            kw["primary"] = int(kw["primary"]) if bool(z["has_primary"]) else None
            kw["seed"] = int(kw["seed"]) if bool(z["has_seed"]) else None
            kw["robot_radius_m"] = float(kw["robot_radius_m"])
            for name in ("direction", "scenario"):
                kw[name] = str(kw[name])
        return cls(**kw)


#: The behaviours whose first tick is the trigger t_trig.
TRIGGER_BEHAVIOURS = ("reorient", "retreat", "reflex")


def safety_gap_m(rec: TrialRecord) -> np.ndarray:
    """(K, M) the paper's ‖p_o − p_r‖ − R_s in m, R_s = r_o + R_robot, from each obstacle's
    closest core point (d_min is its minimum over ticks and moving obstacles)."""
    dist = np.linalg.norm(rec.obstacle_closest - rec.robot_p[:, None, :], axis=2)
    return dist - (rec.obstacle_radius_m[None, :] + rec.robot_radius_m)


def closest_approach(rec: TrialRecord) -> tuple[int, int, float] | None:
    """(tick, obstacle, gap m) of the minimum :func:`safety_gap_m` over DYNAMIC obstacles, or None.

    The first tick wins a tie.
    """
    dyn = np.flatnonzero(rec.obstacle_dynamic)
    if dyn.size == 0:
        return None
    c = safety_gap_m(rec)[:, dyn]
    k, j = np.unravel_index(int(np.argmin(c)), c.shape)
    return int(k), int(dyn[j]), float(c[k, j])


def compute_metrics(rec: TrialRecord, config) -> dict:
    """The metrics of one trial as a JSON-safe dict with keys :data:`METRIC_KEYS`, with the
    thresholds of ``config``: ``mission.recover_speed_m_s`` (m/s, base speed ‖v‖ 3-D under which
    the robot counts as settled), ``mission.recover_hold_s`` (s, how long it must stay settled and
    upright) and ``threat.ttc_epsilon_m_s`` (m/s, the paper's ε in TTC = ‖Δp‖/(max(0, c) + ε), the
    decision layer's own: TTC stays finite for an obstacle that is not closing in, so every
    triggered trial has a TNL).

    Definitions (docs/design.md §5; the choices where it is silent are marked *):

    - ``collision``: any contact with any obstacle (static clutter included). ``fell``: any
      fallen tick.
    - ``recovered``: the trial ENDS settled: every tick of the last ``recover_hold_s`` (a run of
      ticks from some t to the last tick with t_end − t ≥ hold) is upright with ‖v‖ <
      ``recover_speed_m_s``. *A trial shorter than the hold never counts as recovered.*
    - ``success`` = not collision and not fell and recovered.
    - ``d_min_m``: min over ticks and dynamic obstacles of the paper's ‖p_o − p_r‖ − R_s (see
      :func:`safety_gap_m`); None when there is no dynamic obstacle. It can be negative (the
      safety circles overlap) on a success.
    - ``clearance_m``: min over ticks and dynamic obstacles of ``body_clearance_m`` (the real-size
      body); None when not measured or no dynamic obstacle. 0 means touching.
    - ``t_closest_s``: time of the minimum gap to the PRIMARY obstacle (first on a tie);
      None without a primary.
    - ``t_trig_s``: time of the first tick whose behaviour is in :data:`TRIGGER_BEHAVIOURS`; None when
      the controller never reacts. *It may come at or after t_closest (a late reaction).*
    - ``ttc_trig_s``: ground-truth TTC of the primary at t_trig as the paper computes it,
      ‖Δp‖/(max(0, c) + ε) with Δp = p_o − p_r (its closest core point, centre distance),
      c = −v_rel·d̂ the closing speed, v_rel = v_o − v_r, ε = ``ttc_epsilon_m_s``. An obstacle
      that is receding or still at t_trig gets the large ‖Δp‖/ε. *None when ‖Δp‖ = 0.*
    - ``tnl`` = (t_closest − t_trig)/TTC(t_trig); None without a trigger or a primary. Defined
      for every triggered trial: a late trigger (at or after the closest approach, the obstacle
      then receding) gives TNL ≤ 0 — ≈ 0 when it recedes, as the paper's ε makes TTC huge.
    - ``late_trigger``: t_trig ≥ t_closest (the reaction came at or after the closest approach);
      None without a trigger or a primary. :func:`summarize` counts them inside the TNL mean.
    - ``t_recover_s``: the first tick k ≥ max(k_closest, k_trig) (*the trigger tick too, so the
      window cannot end before it starts; tick 0 when neither exists*) from which the robot stays
      upright with ‖v‖ < ``recover_speed_m_s`` for at least ``recover_hold_s``; None if never.
    - ``energy_j`` = Σ energy_increment_j[k] for k_trig ≤ k < k_recover (the work over
      [t_trig, t_recover)); *to the end of the trial (last increment included) when the robot
      never recovers*; None without a trigger.
    """
    recover_speed_m_s, recover_hold_s = config.mission.recover_speed_m_s, config.mission.recover_hold_s
    ttc_epsilon_m_s = config.threat.ttc_epsilon_m_s
    t = rec.t_s
    k_total = rec.n_ticks
    collision = bool(np.any(rec.contact))
    fell = bool(np.any(rec.fallen))

    settled = (np.linalg.norm(rec.robot_v, axis=1) < recover_speed_m_s) & ~rec.fallen
    run_end = _run_ends(settled)
    held = settled & (t[np.maximum(run_end, 0)] - t >= recover_hold_s - _TOL_S)
    recovered = bool(settled[-1] and held[_run_start(settled)])

    clear = safety_gap_m(rec)
    ca = closest_approach(rec)
    d_min = None if ca is None else ca[2]
    dyn = np.flatnonzero(rec.obstacle_dynamic)
    body = None
    if rec.body_clearance_m is not None and dyn.size:
        body = float(np.min(rec.body_clearance_m[:, dyn]))

    k_closest = None if rec.primary is None else int(np.argmin(clear[:, rec.primary]))
    triggers = set(TRIGGER_BEHAVIOURS)
    k_trig = next((k for k, b in enumerate(rec.behaviour) if b in triggers), None)

    ttc = None
    if k_trig is not None and rec.primary is not None:
        dp = rec.obstacle_closest[k_trig, rec.primary] - rec.robot_p[k_trig]
        dist = float(np.linalg.norm(dp))
        if dist > 0.0:
            v_rel = rec.obstacle_v[k_trig, rec.primary] - rec.robot_v[k_trig]
            c = max(0.0, -float(v_rel @ dp) / dist)
            ttc = dist / (c + ttc_epsilon_m_s)
    tnl = late = None
    if k_trig is not None and k_closest is not None:
        late = k_trig >= k_closest
        if ttc is not None:
            tnl = (float(t[k_closest]) - float(t[k_trig])) / ttc

    start = max(k for k in (k_closest, k_trig, 0) if k is not None)
    cand = np.flatnonzero(held[start:])
    k_rec = int(cand[0]) + start if cand.size else None

    energy = None
    if k_trig is not None:
        stop = k_total if k_rec is None else k_rec
        energy = float(np.sum(rec.energy_increment_j[k_trig:stop]))

    out = {
        "success": (not collision) and (not fell) and recovered,
        "collision": collision,
        "fell": fell,
        "recovered": recovered,
        "d_min_m": d_min,
        "clearance_m": body,
        "tnl": tnl,
        "late_trigger": late,
        "energy_j": energy,
        "t_trig_s": None if k_trig is None else float(t[k_trig]),
        "t_closest_s": None if k_closest is None else float(t[k_closest]),
        "t_recover_s": None if k_rec is None else float(t[k_rec]),
        "ttc_trig_s": ttc,
        "direction": rec.direction,
        "scenario": rec.scenario,
        "seed": rec.seed,
    }
    return json_safe(out)


def summarize(results: list[dict]) -> dict:
    """Aggregate :func:`compute_metrics` dicts of one campaign (JSON-safe).

    Returns ``{"asr", "d_min_m", "clearance_m", "tnl", "energy_j", "asr_by_direction",
    "trials_by_direction", "asr_by_scenario", "trials_by_scenario", "trials", "successes",
    "collisions", "falls"}``. ``asr`` = successes/trials (None for no trials). Each of
    ``d_min_m``, ``clearance_m``, ``tnl``, ``energy_j`` is ``{"mean", "std", "n"}`` over the
    SUCCESSFUL trials whose value is not None; ``std`` is the POPULATION standard deviation
    (ddof = 0; 0.0 for a single value); mean and std are None when n = 0. ``clearance_m`` adds
    ``min`` (≥ 0 whenever no success touched anything); ``tnl`` adds ``late``, how many of its n
    trials triggered at or after the closest approach (TNL ≤ 0), and ``no_trigger``, the
    successes without a TNL (the controller never reacted), so no trial leaves the mean unseen. ``asr_by_direction`` maps each direction present to its ASR: front, left, right,
    rear first, then any other label alphabetically; ``asr_by_scenario`` each scenario name to
    its ASR, in the order the scenarios first appear (a suite's order). When a row carries the
    dodgeability oracle's entry, ``feasibility`` is added (:func:`summarize_feasibility`).
    """
    results = list(results)
    n = len(results)
    ok = [r for r in results if r["success"]]

    def stat(key: str) -> dict:
        vals = np.asarray([float(r[key]) for r in ok if r.get(key) is not None], dtype=float)
        if vals.size == 0:
            return {"mean": None, "std": None, "n": 0}
        return {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "n": int(vals.size)}

    clearance = stat("clearance_m")
    clearance["min"] = min((float(r["clearance_m"]) for r in ok if r.get("clearance_m") is not None),
                           default=None)
    tnl = stat("tnl")
    tnl["late"] = sum(1 for r in ok if r.get("tnl") is not None and r.get("late_trigger"))
    tnl["no_trigger"] = sum(1 for r in ok if r.get("tnl") is None)

    present = {r["direction"] for r in results}
    order = [d for d in DIRECTIONS if d in present] + sorted(present - set(DIRECTIONS))
    by_dir, n_dir = {}, {}
    for d in order:
        rows = [r for r in results if r["direction"] == d]
        n_dir[d] = len(rows)
        by_dir[d] = sum(bool(r["success"]) for r in rows) / len(rows)
    by_scn, n_scn = {}, {}
    for name in dict.fromkeys(r["scenario"] for r in results if r.get("scenario") is not None):
        rows = [r for r in results if r.get("scenario") == name]
        n_scn[name] = len(rows)
        by_scn[name] = sum(bool(r["success"]) for r in rows) / len(rows)
    out = {
        "asr": len(ok) / n if n else None,
        "d_min_m": stat("d_min_m"),
        "clearance_m": clearance,
        "tnl": tnl,
        "energy_j": stat("energy_j"),
        "asr_by_direction": by_dir,
        "trials_by_direction": n_dir,
        "asr_by_scenario": by_scn,
        "trials_by_scenario": n_scn,
        "trials": n,
        "successes": len(ok),
        "collisions": sum(bool(r["collision"]) for r in results),
        "falls": sum(bool(r["fell"]) for r in results),
    }
    if any("feasibility" in r for r in results):
        out["feasibility"] = summarize_feasibility(results)
    return out


def _delay_keys(delays_s) -> list[str]:
    return [f"{float(d):g}" for d in sorted({float(d) for d in delays_s})]


def summarize_feasibility(results: list[dict], *, primitives: str | None = None, delays_s=None) -> dict:
    """The dodgeability oracle's figures over a campaign's rows (each with a ``feasibility``
    entry, :mod:`aprebot_sim.oracle.feasibility`; rows without one are left out).

    ``{"primitives": the reference set (every figure is of it), "delays_s": [...], "trials": n
    applicable, "not_applicable": n (the primary does not move), "no_threat": n (a walker whose
    TTC never fell below 2 s: forked 2 s before its closest approach), "dodgeable": {delay:
    share}, "by_scenario": {scenario: {delay: share}}, "won_of_dodgeable": {delay: share of the
    dodgeable trials the controller won}, "lost": {delay: {"not_dodgeable": n, "dodgeable": n,
    "wrong_choice": n, "execution": n}}}`` (each trial's oracle seconds stay in its row). Delays are
    keyed as in the rows (``0``, ``0.1``); a share is None over no trials. ``primitives`` and
    ``delays_s`` default to the rows'."""
    rows = [r for r in results if isinstance(r.get("feasibility"), dict)]
    entries = [r["feasibility"] for r in rows]
    if primitives is None:
        primitives = next((e.get("primitives") for e in entries), None)
    keys = _delay_keys(delays_s) if delays_s is not None else \
        sorted({k for e in entries for k in e.get("delays", {})}, key=float)
    used = [(r, e) for r, e in zip(rows, entries) if e.get("applicable")]

    def share(pairs, k: str):
        vals = [bool(e["delays"].get(k, {}).get("dodgeable")) for _, e in pairs]
        return sum(vals) / len(vals) if vals else None

    by_scn = {}
    for name in dict.fromkeys(r.get("scenario") for r, _ in used if r.get("scenario") is not None):
        pairs = [(r, e) for r, e in used if r.get("scenario") == name]
        by_scn[name] = {k: share(pairs, k) for k in keys}
    won, lost = {}, {}
    for k in keys:
        dodge = [r for r, e in used if e["delays"].get(k, {}).get("dodgeable")]
        won[k] = sum(bool(r["success"]) for r in dodge) / len(dodge) if dodge else None
        counts = {"not_dodgeable": 0, "dodgeable": 0, "wrong_choice": 0, "execution": 0}
        for r, e in used:
            if r["success"]:
                continue
            d = e["delays"].get(k, {})
            if not d.get("dodgeable"):
                counts["not_dodgeable"] += 1
                continue
            counts["dodgeable"] += 1
            if d.get("outcome") in ("wrong_choice", "execution"):
                counts[d["outcome"]] += 1
        lost[k] = counts
    return {
        "primitives": primitives,
        "delays_s": [float(k) for k in keys],
        "trials": len(used),
        "not_applicable": len(entries) - len(used),
        "no_threat": sum(1 for _, e in used if e.get("threat") is False),
        "dodgeable": {k: share(used, k) for k in keys},
        "by_scenario": by_scn,
        "won_of_dodgeable": won,
        "lost": lost,
    }


def format_feasibility(feas: dict) -> str:
    """A few plain-text lines of :func:`summarize_feasibility`: the set, the dodgeable share and
    the won share of those per delay, how the lost trials split, and the share per scenario."""

    def pct(x):
        return "—" if x is None else f"{100.0 * x:5.1f} %"

    keys = [f"{d:g}" for d in feas["delays_s"]]
    head = (f"dodgeable (oracle, reference set {feas['primitives']}; {feas['trials']} trial(s)"
            + (f", {feas['no_threat']} without a threat" if feas.get("no_threat") else "")
            + (f", {feas['not_applicable']} not applicable" if feas.get("not_applicable") else "") + ")")
    rows = [("delay", [f"{k} s".rjust(9) for k in keys]),
            ("dodgeable", [pct(feas["dodgeable"][k]).rjust(9) for k in keys]),
            ("won of those", [pct(feas["won_of_dodgeable"][k]).rjust(9) for k in keys])]
    for name, shares in feas.get("by_scenario", {}).items():
        rows.append((f"  {name}", [pct(shares[k]).rjust(9) for k in keys]))
    width = max(len(k) for k, _ in rows)
    lines = [head] + [f"  {k:<{width}}  " + " ".join(v) for k, v in rows]
    for k in keys:
        c = feas["lost"][k]
        lines.append(f"  lost at {k} s: {c['not_dodgeable']} not dodgeable, {c['dodgeable']} dodgeable "
                     f"({c['wrong_choice']} wrong choice, {c['execution']} right choice badly executed)")
    return "\n".join(lines)


def format_trial(metrics: dict) -> str:
    """A few plain-text lines for one :func:`compute_metrics` dict (extra keys are ignored)."""

    def num(x, fmt: str, unit: str = "") -> str:
        return "—" if x is None else f"{x:{fmt}}{unit}"

    if metrics["success"]:
        verdict = "SUCCESS"
    else:
        why = [w for w, bad in (("collision", metrics["collision"]), ("fell", metrics["fell"]),
                                ("not recovered", not metrics["recovered"])) if bad]
        verdict = "FAILED (" + ", ".join(why) + ")"
    head = f"{metrics.get('scenario') or 'trial'}"
    head += f" seed {metrics['seed']}" if metrics.get("seed") is not None else ""
    head += f", from the {metrics['direction']}" if metrics.get("direction") else ""
    rec = metrics.get("t_recover_s")
    rows = [
        ("result", verdict),
        ("d_min", f"{num(metrics['d_min_m'], '.3f', ' m')}  (closest to the primary at "
                  f"t = {num(metrics['t_closest_s'], '.2f', ' s')})"),
        ("clearance", f"{num(metrics.get('clearance_m'), '.3f', ' m')}  (to the real-size body)"),
        ("trigger", "none" if metrics["t_trig_s"] is None else
                    f"t = {metrics['t_trig_s']:.2f} s, TTC = {num(metrics['ttc_trig_s'], '.2f', ' s')}"),
        ("TNL", num(metrics["tnl"], ".3f") + ("  (late: at or after the closest approach)"
                                              if metrics.get("late_trigger") else "")),
        ("E", num(metrics["energy_j"], ".1f", " J") + ("" if metrics["energy_j"] is None else
              f"  (trigger to {'recovery at t = %.2f s' % rec if rec is not None else 'the end'})")),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join([head] + [f"  {k:<{width}}  {v}" for k, v in rows])


def format_summary(summary: dict, title: str = "") -> str:
    """A plain-text table of a :func:`summarize` result (ASR %, d_min, TNL, E, ASR per direction, N)."""

    def pct(x):
        return "—" if x is None else f"{100.0 * x:5.1f} %"

    def pm(s: dict, unit: str, digits: int) -> str:
        if s["mean"] is None:
            return "—"
        txt = f"{s['mean']:.{digits}f} ± {s['std']:.{digits}f}{unit}"
        return f"{txt}  (n={s['n']})"

    clear = summary.get("clearance_m") or {"mean": None}
    tnl = summary["tnl"]
    rows = [
        ("trials", f"{summary['trials']}  (successes {summary['successes']}, collisions "
                   f"{summary['collisions']}, falls {summary['falls']})"),
        ("ASR", pct(summary["asr"])),
        ("d_min", pm(summary["d_min_m"], " m", 3)),
        ("clearance", pm(clear, " m", 3) + ("" if clear.get("min") is None else f", min {clear['min']:.3f} m")),
        ("TNL", pm(tnl, "", 3) + (f", {tnl['late']} late (TNL <= 0)" if tnl.get("late") else "")
                + (f", {tnl['no_trigger']} success(es) without a trigger" if tnl.get("no_trigger") else "")),
        ("E", pm(summary["energy_j"], " J", 1)),
    ]
    for d, a in summary["asr_by_direction"].items():
        rows.append((f"ASR {d}", f"{pct(a)}  (n={summary['trials_by_direction'][d]})"))
    for name, a in summary.get("asr_by_scenario", {}).items():
        rows.append((f"ASR {name}", f"{pct(a)}  (n={summary['trials_by_scenario'][name]})"))
    width = max(len(k) for k, _ in rows)
    lines = [title, "-" * max(len(title), 32)] if title else []
    lines += [f"{k:<{width}}  {v}" for k, v in rows]
    if summary.get("errors"):
        lines.append(f"{'errors':<{width}}  {summary['errors']} trial(s) raised an error (not counted above)")
    if summary.get("not_run"):
        lines.append(f"{'not run':<{width}}  {summary['not_run']} trial(s) not run yet: run the same command again")
    if summary["trials"]:
        lines.append("(d_min, clearance, TNL, E: mean ± population std over successful trials)")
    return "\n".join(lines)


# --------------------------------------------------------------------------- helpers


def _floats(name: str, value, ndim: int, shape: tuple | None = None) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected numbers, {exc}") from None
    if a.ndim != ndim or (shape is not None and a.shape != shape):
        want = shape if shape is not None else f"{ndim}-D"
        raise ValueError(f"{name}: expected shape {want}, found {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or inf")
    return a


def _bools(name: str, value, shape: tuple) -> np.ndarray:
    a = np.asarray(value)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, found {a.shape}")
    if a.dtype != bool:
        if not (np.issubdtype(a.dtype, np.number) and np.all((a == 0) | (a == 1))):
            raise ValueError(f"{name}: expected booleans (or 0/1)")
        a = a.astype(bool)
    return a.copy()


def _run_ends(flag: np.ndarray) -> np.ndarray:
    """For each tick, the last index of the run of True starting there (−1 where False)."""
    out = np.full(flag.shape[0], -1, dtype=np.int64)
    end = -1
    for k in range(flag.shape[0] - 1, -1, -1):
        if flag[k]:
            end = k if end < 0 else end
            out[k] = end
        else:
            end = -1
    return out


def _run_start(flag: np.ndarray) -> int:
    """First index of the final run of True (len(flag)−1 when the last tick is False)."""
    k = flag.shape[0] - 1
    while k > 0 and flag[k] and flag[k - 1]:
        k -= 1
    return k


def json_safe(v):
    """``v`` with numpy scalars made Python ones and NaN/infinities made None, recursing into
    dicts, lists and tuples (so ``json.dumps`` writes valid JSON)."""
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [json_safe(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v
