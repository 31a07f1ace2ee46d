"""How well the simulated Go2 tracks velocity steps, how fast it can sidestep, and how fast the
simulation runs (``aprebot bench locomotion``).

Every trial starts standing on flat ground, holds a zero command for ``settle_s``, then steps
the command and holds it; the steady state is the mean of the tracked quantity (heading-frame
vx, vy m/s or yaw rate rad/s) over the last ``average_s`` of the step. The seed sets the initial
heading and a small joint-angle perturbation (±0.02 rad), so the numbers are reproducible.
"""

from __future__ import annotations

import dataclasses
import math
import time

import mujoco
import numpy as np

from aprebot_sim.world.go2 import Go2, Go2Settings, add_ground, go2_spec
from aprebot_sim.world.locomotion import Locomotion, LocomotionSettings, WalkingPolicy

__all__ = [
    "TRACKING_STEPS", "LATERAL_STEPS_M_S", "FAST_SLEW_PER_TICK", "measure_tracking",
    "format_report",
]

_AXES = ("vx", "vy", "wz")
_UNITS = {"vx": "m/s", "vy": "m/s", "wz": "rad/s"}
#: (axis, magnitude) of the tracking steps.
TRACKING_STEPS = (
    ("vx", 0.5), ("vx", 1.0), ("vx", -0.5), ("vy", 0.3), ("vy", 0.6), ("wz", 1.0), ("wz", 2.0),
)
#: Lateral step magnitudes of the sidestep sweep, m/s.
LATERAL_STEPS_M_S = tuple(round(0.4 + 0.2 * i, 1) for i in range(9))
#: Slew per tick of the "raised" sidestep configuration (vx m/s, vy m/s, ω_z rad/s).
FAST_SLEW_PER_TICK = (0.5, 0.5, 0.5)
FAST_LIMITS = ((-2.0, -2.0, -4.0), (2.0, 2.0, 4.0))
#: A step counts as tracked when its steady state is within this fraction of the command.
TRACKED_WITHIN = 0.20
RISE_WINDOW_S = 0.1
PEAK_WINDOW_S = 0.25


class _Rig:
    """One compiled Go2 on a floor, its locomotion stack and the wall-clock spent in it."""

    def __init__(self, go2_params: Go2Settings, params: LocomotionSettings, policy: WalkingPolicy):
        spec = go2_spec(go2_params)
        add_ground(spec)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.go2 = Go2(self.model)
        self.loco = Locomotion(self.model, self.go2, params, policy)
        self.sim_s = 0.0
        self.wall_s = 0.0
        self.policy_s = 0.0
        self.physics_s = 0.0
        self.ticks = 0

    def with_params(self, params: LocomotionSettings) -> None:
        self.loco = Locomotion(self.model, self.go2, params, self.loco.policy)

    def trial(self, command: tuple[float, float, float], rng: np.random.Generator,
              settle_s: float, step_s: float) -> tuple[np.ndarray, bool, str, float]:
        """Stand, settle, step to ``command``; returns the per-tick heading-frame velocities of
        the step, whether it fell (and why), and the mean mechanical power, W."""
        m, d, go2, loco = self.model, self.data, self.go2, self.loco
        mujoco.mj_resetData(m, d)
        go2.reset(d, yaw=float(rng.uniform(-math.pi, math.pi)))
        d.qpos[go2.qpos_adr] += rng.uniform(-0.02, 0.02, size=12)
        mujoco.mj_forward(m, d)
        loco.reset()
        dt = loco.params.control_dt_s
        n_settle, n_step = round(settle_s / dt), round(step_s / dt)
        velocities = np.zeros((n_step, 3))
        fell, reason, energy = False, "", 0.0
        substeps = loco.substeps
        start = time.perf_counter()
        for k in range(n_settle + n_step):
            if k == n_settle:
                loco.set_command(*command)
            t0 = time.perf_counter()
            loco.update(d)
            t1 = time.perf_counter()
            mujoco.mj_step(m, d, nstep=substeps)
            self.physics_s += time.perf_counter() - t1
            self.policy_s += t1 - t0
            if k >= n_settle:
                velocities[k - n_settle] = go2.heading_velocity(d)
                energy += go2.mechanical_power_w(d) * dt
            down, why = go2.fallen(d)
            if down:
                fell, reason = True, why
                velocities = velocities[: max(0, k - n_settle + 1)]
                break
        self.wall_s += time.perf_counter() - start
        done = k + 1
        self.sim_s += done * dt
        self.ticks += done
        power = energy / max(dt, len(velocities) * dt)
        return velocities, fell, reason, power


def _steady(velocities: np.ndarray, axis: int, average_s: float, dt: float) -> float:
    n = max(1, round(average_s / dt))
    if len(velocities) == 0:
        return float("nan")
    return float(velocities[-n:, axis].mean())


def _moving_mean(x: np.ndarray, window_s: float, dt: float) -> np.ndarray:
    n = max(1, round(window_s / dt))
    if len(x) < n:
        return np.zeros(0)
    c = np.cumsum(np.r_[0.0, x])
    return (c[n:] - c[:-n]) / n


def _rise_time_s(velocities: np.ndarray, axis: int, target: float, dt: float) -> float | None:
    """First time the tracked quantity (0.1 s moving mean, which hides the gait's ripple)
    reaches 90 % of the command, s from the step (None if never)."""
    smooth = _moving_mean(np.sign(target) * velocities[:, axis], RISE_WINDOW_S, dt)
    reached = np.flatnonzero(smooth >= 0.9 * abs(target))
    return round(float((reached[0] + round(RISE_WINDOW_S / dt)) * dt), 3) if len(reached) else None


def _overshoot(velocities: np.ndarray, axis: int, target: float, dt: float) -> float | None:
    """Peak of the 0.25 s moving mean beyond the command, as a fraction of the command."""
    smooth = _moving_mean(np.sign(target) * velocities[:, axis], PEAK_WINDOW_S, dt)
    if len(smooth) == 0:
        return None
    return round(max(0.0, float(smooth.max()) - abs(target)) / abs(target), 3)


def _step_row(rig: _Rig, axis_name: str, value: float, rng, settle_s, step_s, average_s) -> dict:
    axis = _AXES.index(axis_name)
    command = [0.0, 0.0, 0.0]
    command[axis] = value
    velocities, fell, reason, power = rig.trial(tuple(command), rng, settle_s, step_s)
    dt = rig.loco.params.control_dt_s
    steady = _steady(velocities, axis, average_s, dt)
    others = [a for a in range(3) if a != axis]
    cross = {_AXES[a]: round(_steady(velocities, a, average_s, dt), 4) for a in others}
    return {
        "axis": axis_name,
        "unit": _UNITS[axis_name],
        "command": value,
        "steady": round(steady, 4),
        "abs_error": round(abs(steady - value), 4) if math.isfinite(steady) else None,
        "rise_time_s": _rise_time_s(velocities, axis, value, dt),
        "overshoot": _overshoot(velocities, axis, value, dt),
        "cross": cross,
        "mean_power_w": round(power, 1),
        "fell": fell,
        "fall_reason": reason,
    }


def _lateral_sweep(rig: _Rig, params: LocomotionSettings, rng, settle_s, step_s, average_s):
    rig.with_params(params)
    rows = []
    for vy in LATERAL_STEPS_M_S:
        row = _step_row(rig, "vy", vy, rng, settle_s, step_s, average_s)
        row["tracked"] = bool(not row["fell"] and row["abs_error"] is not None
                              and row["abs_error"] <= TRACKED_WITHIN * vy)
        rows.append({k: row[k] for k in ("command", "steady", "abs_error", "rise_time_s",
                                         "fell", "fall_reason", "tracked")})
    tracked = [r["command"] for r in rows if r["tracked"]]
    return {
        "slew_per_tick": list(params.slew_per_tick),
        "command_min": list(params.command_min),
        "command_max": list(params.command_max),
        "steps": rows,
        "largest_tracked_m_s": max(tracked) if tracked else None,
        "falls": sum(r["fell"] for r in rows),
    }


def measure_tracking(
    seed: int = 0, go2_params: Go2Settings = Go2Settings(), params: LocomotionSettings | None = None,
    *, step_s: float = 3.0, settle_s: float = 1.0, average_s: float = 1.5, lateral: bool = True,
) -> dict:
    """Step-response tracking, the sidestep sweep and the real-time factor, as a JSON-able dict.

    ``tracking``: one row per :data:`TRACKING_STEPS` entry (steady state, absolute error, rise
    time to 90 %, overshoot of the 0.25 s mean as a fraction of the command, the other axes'
    drift, mean mechanical power, fell). ``fastest_lateral_step``:
    the vy sweep with ``params`` as given (``default``) and with slew
    :data:`FAST_SLEW_PER_TICK` and limits raised (``raised``), each with the largest step
    tracked within 20 % without falling. ``real_time_factor``: simulated s per wall s, on one
    core (physics and policy; single-threaded). ``params`` defaults to
    ``LocomotionSettings`` at ``go2_params``' physics step.
    """
    if params is None:
        params = LocomotionSettings(physics_dt_s=go2_params.physics_dt_s)
    rng = np.random.default_rng(seed)
    policy = WalkingPolicy()
    rig = _Rig(go2_params, params, policy)
    tracking = [_step_row(rig, axis, value, rng, settle_s, step_s, average_s)
                for axis, value in TRACKING_STEPS]
    result: dict = {
        "seed": seed,
        "step_s": step_s,
        "settle_s": settle_s,
        "average_s": average_s,
        "physics_dt_s": rig.model.opt.timestep,
        "cone": "elliptic" if go2_params.elliptic_cone else "pyramidal",
        "control_dt_s": params.control_dt_s,
        "trim": params.trim,
        "slew_per_tick": list(params.slew_per_tick),
        "tracking": tracking,
    }
    if lateral:
        fast = dataclasses.replace(params, slew_per_tick=FAST_SLEW_PER_TICK,
                                   command_min=FAST_LIMITS[0], command_max=FAST_LIMITS[1])
        result["fastest_lateral_step"] = {
            "default": _lateral_sweep(rig, params, rng, settle_s, step_s, average_s),
            "raised": _lateral_sweep(rig, fast, rng, settle_s, step_s, average_s),
            "tracked_within": TRACKED_WITHIN,
        }
    ticks = max(1, rig.ticks)
    result["timing"] = {
        "sim_s": round(rig.sim_s, 2),
        "wall_s": round(rig.wall_s, 3),
        "real_time_factor": round(rig.sim_s / rig.wall_s, 1) if rig.wall_s > 0 else None,
        "physics_us_per_tick": round(rig.physics_s / ticks * 1e6, 1),
        "policy_us_per_tick": round(rig.policy_s / ticks * 1e6, 1),
        "substeps": rig.loco.substeps,
    }
    result["real_time_factor"] = result["timing"]["real_time_factor"]
    return result


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def _pct(fraction) -> str:
    return "-" if fraction is None else f"{100 * fraction:.0f} %"


def format_report(d: dict) -> str:
    """The result of :func:`measure_tracking` as plain-text tables."""
    lines = [
        f"Go2 locomotion benchmark (seed {d['seed']}; physics dt {d['physics_dt_s']} s, "
        f"{d['cone']} friction cones, control "
        f"{d['control_dt_s']} s; trim {'on' if d['trim'] else 'off'}; slew "
        f"{tuple(d['slew_per_tick'])} per tick)",
        f"Steps from standing: settle {d['settle_s']} s, hold {d['step_s']} s, steady state = "
        f"mean of the last {d['average_s']} s",
        "",
        f"{'axis':>4} {'command':>8} {'steady':>8} {'|error|':>8} {'rise90 s':>8} "
        f"{'overshoot':>9} {'drift (other axes)':>26} {'power W':>8}  fell",
    ]
    for r in d["tracking"]:
        drift = ", ".join(f"{k} {_fmt(v)}" for k, v in r["cross"].items())
        fell = f"yes ({r['fall_reason']})" if r["fell"] else "no"
        lines.append(
            f"{r['axis']:>4} {r['command']:>8.2f} {_fmt(r['steady']):>8} {_fmt(r['abs_error']):>8} "
            f"{_fmt(r['rise_time_s'], 2):>8} {_pct(r['overshoot']):>9} {drift:>26} "
            f"{_fmt(r['mean_power_w'], 0):>8}  {fell}"
            f"   [{r['unit']}]"
        )
    lateral = d.get("fastest_lateral_step")
    if lateral:
        pct = round(100 * lateral["tracked_within"])
        for name in ("default", "raised"):
            sweep = lateral[name]
            lines += [
                "",
                f"Sidestep sweep, {name}: slew {tuple(sweep['slew_per_tick'])} per tick, limits "
                f"{tuple(sweep['command_min'])} .. {tuple(sweep['command_max'])}",
                f"{'vy cmd':>7} {'vy m/s':>8} {'|error|':>8} {'rise90 s':>8} tracked  fell",
            ]
            for r in sweep["steps"]:
                fell = f"yes ({r['fall_reason']})" if r["fell"] else "no"
                tracked = "yes" if r["tracked"] else "no"
                lines.append(f"{r['command']:>7.1f} {_fmt(r['steady']):>8} "
                             f"{_fmt(r['abs_error']):>8} {_fmt(r['rise_time_s'], 2):>8} "
                             f"{tracked:>7}  {fell}")
            lines.append(f"largest step tracked within {pct} % without falling: "
                         f"{_fmt(sweep['largest_tracked_m_s'], 1)} m/s ({sweep['falls']} falls)")
    t = d["timing"]
    lines += [
        "",
        f"Real-time factor {_fmt(t['real_time_factor'], 1)}x on one core ({t['sim_s']} s simulated "
        f"in {t['wall_s']} s; per 20 ms tick: physics {t['physics_us_per_tick']} us over "
        f"{t['substeps']} substeps, policy and command pipeline {t['policy_us_per_tick']} us)",
    ]
    return "\n".join(lines)
