"""The dodgeability oracle: could any reference motion have avoided a trial's threat?

For one trial (``aprebot eval --feasibility 0,0.1,0.2``), :class:`ForkTap` watches the mission
and keeps a :class:`Snapshot` of the simulated robot at the **onset** — the moment the primary
obstacle becomes a threat — plus each perception delay; after the mission (its metrics taken),
:func:`evaluate` rolls out every primitive of a reference set (:mod:`aprebot_sim.oracle.primitives`)
from each snapshot, with the same physics step (:meth:`aprebot_sim.world.scene.World.step_tick`:
contacts on the real-size body hulls), and reports which of them neither touched an obstacle
nor fell. Dodgeable at a delay = some primitive did. The robot is left as the mission left it.

The onset (:func:`fixed_onset`, :func:`ttc_s`):

- a ball: its release (``start_s``); a stick: the poke's start (``start_s``);
- a person: the end of its pause (``pause_window_s[1]``), else the start of its last speed-up
  (``accel_s``), when that falls inside the trial; else, a steady walker: the first tick its
  time to contact drops below :data:`ONSET_TTC_S` (2 s) — the distance from the robot's base to
  the person's surface over the person's own speed toward the base (the robot's motion is left
  out, so a robot that backs away early does not postpone the onset);
- a walker whose TTC never drops below 2 s (it stops short, or walks past) is **no threat**
  (``threat`` false): the fork is then its predicted closest approach to where the robot stood
  at the start, less 2 s (:func:`closest_approach_s`), so the trial still gets a figure;
- a trial whose primary does not move is not applicable.

A rollout (:func:`rollout`) starts from the snapshot's true state: the physics, the world clock
and obstacles, and the walking policy's command pipeline and memory. Any skill the controller
was running is cancelled (the oracle asks what the robot could do from that state, not what its
controller had committed to; the walking policy restarts from zero memory, as after a skill).
Before a ``skill`` primitive's ``offset_s`` the walking policy keeps the command the robot was
executing at the fork (the previous tick's command: the controller's command of the fork tick
is already its reaction); a ``walk`` primitive holds its ``v_body`` through the slew limits; a
``stand`` a zero command. The rollout stops at the first contact with any obstacle (static
clutter too: a dodge into a wall is no dodge) or fall (the mission's test,
``config.sim.fall_height_m``/``fall_tilt_rad``), and otherwise once the primary has passed: its
predicted closest approach to the base at the fork plus :data:`TAIL_S`, and on while it still
closes in within 1 m, at most :data:`MAX_EXTRA_S` more; never past the trial's end.

Under the simulated dynamics perturbations (:mod:`aprebot_sim.world.dynamics`): a rollout of a
robot with a joint delay (``joint_delay_s``) carries the joint commands in flight at the
snapshot and pushes its own through the same line (the servos are the robot's); one with an
action (command) delay (``action_delay_s``) drops the controller's commands in flight at the
snapshot — they are what the controller had committed to, as its running skill — and its
primitive acts at once, as without the delay (a rollout drives the robot directly, not through
``SimRobot.send``): the command path's D is then part of the reaction delay, so a controller
reacting at the onset + δ acts at the onset + δ + D. The fork's command is the one the robot
was executing (the latest that arrived; the fork tick's own is still in flight). The
controller's skills are taken from the robot's record of what it started, with the time each
started (its request's arrival), since ``tick.started`` never sees a delayed start.

A lost trial is then attributed at each delay (:func:`outcome`): not dodgeable; dodgeable, but
no reference motion of the kind the controller answered with survives (:func:`response_family`:
the skill and side it started, else the way it walked, or standing) — the wrong choice; or one
does — the right choice, badly executed.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from aprebot_sim.oracle.primitives import Primitive, PrimitiveSet, load_primitive_set
from aprebot_sim.world.scene import CLEARANCE_RANGE_M

__all__ = ["ONSET_TTC_S", "TAIL_S", "MAX_EXTRA_S", "Onset", "Snapshot", "ForkTap", "RolloutResult",
           "fixed_onset", "ttc_s", "closest_approach_s", "rollout", "evaluate", "primitive_family",
           "delay_key", "reference_set", "outcome", "skill_family", "response_family"]

#: A steady walker becomes a threat when its time to contact drops below this (s).
ONSET_TTC_S = 2.0
#: A rollout runs this long past the primary's predicted closest approach (s).
TAIL_S = 0.8
#: ... and at most this much longer while the primary still closes in within :data:`CHASE_M` (s).
MAX_EXTRA_S = 2.0
CHASE_M = 1.0
_EPS_S = 1e-9
_SETS: dict[str, PrimitiveSet] = {}


def reference_set(name: str) -> PrimitiveSet:
    """The reference set ``name`` (loaded once per process: :func:`load_primitive_set`)."""
    if name not in _SETS:
        _SETS[name] = load_primitive_set(name)
    return _SETS[name]


def delay_key(delay_s: float) -> str:
    """The JSON key of a delay: ``0``, ``0.1``, ``0.25`` (shortest form, s)."""
    return f"{float(delay_s):g}"


def primitive_family(prim: Primitive) -> str:
    """What a primitive does, in the terms a controller's response is compared in: the skill
    with its side (``hop_left``, ``hop_right``, ``backoff``, ``crouch``, ``jump``), a walk's
    name (``walk_front_left``: its direction) or ``stand``."""
    if prim.kind == "skill":
        return skill_family(prim.skill, prim.direction)
    return "stand" if prim.kind == "stand" else prim.name


#: A controller that starts no skill "stands" when its mean commanded speed over the
#: :data:`RESPONSE_S` after the onset stays under this (m/s); else it walks the nearest way.
STAND_M_S = 0.2
RESPONSE_S = 0.5


def response_family(skills, commands, onset_s: float, pset: PrimitiveSet) -> tuple[str, dict | None]:
    """The controller's response to the threat in :func:`primitive_family`'s terms, and the
    skill it started (or None): its first skill from :data:`RESPONSE_S` before the onset on
    (a skill lasts ~0.7 s: one started just before is still the answer); without one, its mean
    commanded (vx, vy) over the :data:`RESPONSE_S` from the onset: ``stand`` under
    :data:`STAND_M_S`, else the walk primitive of ``pset`` nearest in direction."""
    first = next((s for s in skills if s[0] >= onset_s - RESPONSE_S), None)
    if first is not None:
        t, name, direction, intensity = first
        return skill_family(name, direction), {"t_s": round(t, 4), "skill": name, "direction": direction,
                                               "intensity": intensity}
    v = [c[1:] for c in commands if onset_s - _EPS_S <= c[0] < onset_s + RESPONSE_S]
    mean = np.mean(v, axis=0) if v else np.zeros(2)
    walks = [p for p in pset.primitives if p.kind == "walk"]
    if float(np.hypot(*mean)) < STAND_M_S or not walks:
        return "stand", None
    heading = math.atan2(mean[1], mean[0])
    near = min(walks, key=lambda p: abs(math.remainder(math.atan2(p.v_body[1], p.v_body[0]) - heading, math.tau)))
    return near.name, None


def skill_family(name: str, direction: float) -> str:
    """A skill's family name: ``hop_left``/``hop_right`` by the sign of ``direction``, else the name."""
    if name == "hop":
        return "hop_left" if direction > 0 else "hop_right"
    return str(name)


@dataclass(frozen=True)
class Onset:
    """When the primary became a threat: ``t_s`` (s, trial clock), by which ``rule`` (release,
    poke, pause_end, acceleration, ttc, closest_approach-2s); ``threat`` false for the last."""

    t_s: float
    rule: str
    threat: bool = True


def fixed_onset(obstacle, duration_s: float) -> Onset | None:
    """The onset known from the obstacle's script (ball, stick, a person's pause end or speed-up
    inside the trial); None for a steady walker (the TTC rule decides live) or anything else."""
    kind = getattr(obstacle, "kind", "")
    if kind == "ball":
        return Onset(float(obstacle.start_s), "release")
    if kind == "stick":
        return Onset(float(obstacle.start_s), "poke")
    if kind == "human":
        pause = obstacle.pause_window_s
        if pause is not None and pause[1] < duration_s:
            return Onset(float(pause[1]), "pause_end")
        if obstacle.accel_s is not None and obstacle.accel_s < duration_s:
            return Onset(float(obstacle.accel_s), "acceleration")
    return None


def ttc_s(obstacle, t_s: float, base_m) -> float:
    """Ground-truth time to contact (s) of ``obstacle`` with the base at ``base_m`` (3,) m, W:
    its surface distance over its own speed toward the base; inf when it does not close in."""
    base = np.asarray(base_m, dtype=float)
    core = obstacle.closest_point(t_s, base)
    gap = base - core
    dist = float(np.linalg.norm(gap))
    surface = dist - obstacle.radius_m
    if surface <= 0.0:
        return 0.0
    closing = float(obstacle.state(t_s)[1] @ gap) / dist
    return surface / closing if closing > 0.0 else math.inf


def closest_approach_s(obstacle, point_m, t0_s: float, t1_s: float, dt_s: float) -> float:
    """First time in [t0, t1] (on a ``dt_s`` grid) at which ``obstacle``'s surface comes within
    1 mm of its nearest to the fixed ``point_m`` (3,) m (a stick resting at full stroke, or a
    person standing, stays nearest: the first moment counts)."""
    n = max(1, int(math.ceil((t1_s - t0_s) / dt_s - 1e-6)))
    times = t0_s + dt_s * np.arange(n + 1)
    times[-1] = min(times[-1], t1_s)
    d = np.array([obstacle.surface_distance_m(float(t), point_m) for t in times])
    return float(times[int(np.flatnonzero(d <= d.min() + 1e-3)[0])])


@dataclass
class Snapshot:
    """The simulated robot's state at one tick: MuJoCo's data (all of it: the derived quantities
    the next tick reads too, so a restored run repeats the original to the bit), the world's
    clock, obstacle states and hull switch, the servo gains, and the walking stack's command
    pipeline and policy memory. ``command`` (3,) is what the walking policy executes from here,
    ``skill`` the controller's skill running at the snapshot (None: none). ``joint_delay``: the
    joint commands still on their way to the servos when the robot runs with a joint delay
    (:class:`aprebot_sim.world.dynamics.JointDelay`; () without one): a rollout of the delayed
    robot starts with them in the line and pushes its own. ``commands``: the controller's
    commands still on their way to the robot when it runs with an action (command) delay
    (:class:`aprebot_sim.world.dynamics.CommandDelay`; () without one): restored with the rest,
    so the mission's state comes back exactly, but a rollout drops them (:func:`rollout`)."""

    t_s: float
    data: mujoco.MjData
    world: tuple
    loco: tuple
    gains: tuple
    command: np.ndarray
    skill: str | None = None
    player: tuple = ()
    joint_delay: tuple = ()
    commands: tuple = ()

    @classmethod
    def capture(cls, robot, command=None, skill: str | None = None) -> "Snapshot":
        w, lo, pl, m = robot.world, robot.loco, robot.skills, robot.model
        ids = robot.go2.actuator_ids
        return cls(
            t_s=float(w.t_s), data=copy.copy(w.data),
            world=(w.t_s, w.obstacle_p.copy(), w.obstacle_v.copy(), w._hulls_on, w.contact_since.copy(),
                   w.energy_since_j),
            loco=(lo.command.copy(), lo.applied_command.copy(), lo.walk_command.copy(), lo.measured_velocity.copy(),
                  lo.filtered_command.copy(), lo.trim.copy(), lo.ticks, lo.policy.last_action.copy()),
            gains=(m.actuator_gainprm[ids].copy(), m.actuator_biasprm[ids].copy()),
            command=np.array(lo.command if command is None else command, dtype=float).reshape(3),
            skill=skill, player=(pl.plan, pl.t0_s, pl._gains, pl.completed, pl.refused),
            joint_delay=() if w.joint_delay is None else w.joint_delay.state(),
            commands=() if getattr(robot, "command_delay", None) is None else robot.command_delay.state())

    def restore(self, robot) -> None:
        """Put ``robot`` back in this state (its own arrays, written in place)."""
        w, lo, pl, m = robot.world, robot.loco, robot.skills, robot.model
        mujoco.mj_copyData(w.data, m, self.data)
        w.t_s, p, v, hulls, contact, energy = self.world
        w.obstacle_p, w.obstacle_v = p.copy(), v.copy()
        # the hull switch (World.step_tick toggles the hulls' conaffinity: model state)
        if len(w._hulls):
            m.geom_conaffinity[w._hulls] = w._hull_affinity if hulls else 0
        w._hulls_on = hulls
        w.contact_since[:] = contact
        w.energy_since_j = energy
        cmd, applied, walk, measured, filtered, trim, ticks, last = self.loco
        lo.command, lo.applied_command, lo.walk_command = cmd.copy(), applied.copy(), walk.copy()
        lo.measured_velocity, lo.filtered_command, lo.trim = measured.copy(), filtered.copy(), trim.copy()
        lo.ticks = ticks
        lo.policy.last_action[:] = last
        ids = robot.go2.actuator_ids
        m.actuator_gainprm[ids], m.actuator_biasprm[ids] = self.gains
        pl.plan, pl.t0_s, pl._gains, pl.completed, pl.refused = self.player
        if w.joint_delay is not None:
            w.joint_delay.restore(self.joint_delay)
        if getattr(robot, "command_delay", None) is not None:
            robot.command_delay.restore(self.commands)


@dataclass
class RolloutResult:
    """One primitive from one fork: ``hit`` (a contact with any obstacle), ``fell``,
    ``clearance_m`` the smallest distance from the primary to the real-size body (0 on a hit;
    :data:`aprebot_sim.world.scene.CLEARANCE_RANGE_M` when it never came nearer), ``ticks`` run."""

    name: str
    hit: bool
    fell: bool
    clearance_m: float
    ticks: int

    @property
    def dodged(self) -> bool:
        return not (self.hit or self.fell)


def rollout(robot, snap: Snapshot, prim: Primitive, primary: int, t_pass_s: float, t_max_s: float) -> RolloutResult:
    """Play ``prim`` from ``snap`` on ``robot`` (see the module's doc) until the primary (index
    ``primary``) has passed: ``t_pass_s`` (s), then on while it closes in within 1 m, never past
    ``t_max_s``."""
    w = robot.world
    hook, w.substep_hook = w.substep_hook, None  # no sensors in a rollout: the LiDAR's scan clock stays where the mission left it
    try:
        return _rollout(robot, snap, prim, primary, t_pass_s, t_max_s)
    finally:
        w.substep_hook = hook


def _rollout(robot, snap: Snapshot, prim: Primitive, primary: int, t_pass_s: float, t_max_s: float) -> RolloutResult:
    snap.restore(robot)
    w, loco, player, go2, d = robot.world, robot.loco, robot.skills, robot.go2, robot.world.data
    limits = (robot.config.sim.fall_height_m, robot.config.sim.fall_tilt_rad)
    player.cancel()
    if getattr(robot, "command_delay", None) is not None:  # the controller's commands in flight: dropped
        robot.command_delay.clear()
    if snap.skill is not None:
        loco.reset()  # the walking policy takes over from a skill: zero memory, as SkillPlayer.drive
    if prim.kind == "stand":
        loco.set_command(0.0, 0.0, 0.0)
    elif prim.kind == "walk":
        loco.set_command(prim.v_body[0], prim.v_body[1], 0.0)
    else:
        loco.set_command(*snap.command)
    t_skill = snap.t_s + prim.offset_s if prim.kind == "skill" else math.inf
    w.contact_since[:] = False
    ob = w.obstacles[primary]
    t_stop = min(t_pass_s, t_max_s)
    t_limit = min(t_pass_s + MAX_EXTRA_S, t_max_s)
    clearance, ticks, hit, fell = math.inf, 0, False, False
    while w.t_s < t_limit - _EPS_S:
        t = w.t_s
        if t >= t_stop - _EPS_S and not _closing_in(ob, t, go2.base_position(d)):
            break
        if t >= t_skill - _EPS_S:
            player.start_plan(prim.plan, t)
            t_skill = math.inf
        player.drive(d, t, loco, (0.0, 0.0, 0.0))  # after the skill: stand
        if w.joint_delay is not None:  # the delayed robot's joint commands reach its servos late here too
            w.joint_delay.push(d, *player.servo_command())
        w.step_tick()
        ticks += 1
        if w.contact_since.any():
            hit, clearance = True, 0.0
            break
        if go2.fallen(d, *limits)[0]:
            fell = True
            break
        # measured up to the nearest so far: farther cannot lower the minimum, and is skipped
        clearance = min(clearance, float(w.body_clearance_m(min(clearance, CLEARANCE_RANGE_M))[primary]))
    player.cancel()
    return RolloutResult(prim.name, hit, fell, min(clearance, CLEARANCE_RANGE_M), ticks)


def _closing_in(ob, t_s: float, base) -> bool:
    """Whether ``ob`` is within :data:`CHASE_M` of the base and still moving toward it."""
    core = ob.closest_point(t_s, base)
    gap = np.asarray(base, dtype=float) - core
    dist = float(np.linalg.norm(gap))
    if dist - ob.radius_m > CHASE_M or dist <= 0.0:
        return dist <= 0.0
    return float(ob.state(t_s)[1] @ gap) / dist > 0.05


class ForkTap:
    """A :class:`aprebot.robot.mission.MissionTap` that snapshots ``robot`` at the onset of
    ``trial``'s primary plus each of ``delays_s`` (s), and notes the skills the controller starts.
    It never raises: a tap that raised would be counted in the mission's counters, and the
    trial's metrics must not depend on the oracle. A failure is kept in :attr:`error` instead,
    and :func:`evaluate` raises it after the mission (the campaign records the trial as an error
    and runs it again on resume: no figure rather than one from missing snapshots)."""

    def __init__(self, robot, trial, delays_s):
        self.robot = robot
        self.trial = trial
        self.delays_s = tuple(sorted({float(x) for x in delays_s}))
        self.primary = int(robot.primary_index)
        self.obstacle = robot.obstacles[self.primary]
        self.applicable = bool(self.obstacle.dynamic)
        self.fixed = fixed_onset(self.obstacle, trial.duration_s) if self.applicable else None
        self.ttc: Onset | None = None
        self.fallback: Onset | None = None
        if self.applicable and self.fixed is None:
            start = robot.true_base_position()
            t_c = closest_approach_s(self.obstacle, start, 0.0, trial.duration_s, robot.control_period_s)
            self.fallback = Onset(max(0.0, t_c - ONSET_TTC_S), "closest_approach-2s", threat=False)
        #: (onset rule, delay) -> Snapshot
        self.snapshots: dict[tuple[str, float], Snapshot] = {}
        #: skills the controller started: (t s, name, direction, intensity); its commands (t s, vx, vy m/s body)
        self.skills: list[tuple[float, str, float, float]] = []
        self.commands: list[tuple[float, float, float]] = []
        self.error: str | None = None
        self._prev_command = np.zeros(3)
        self._skills_seen = 0  # entries of the robot's skill_log taken (with an action delay)

    def on_mission_tick(self, tick) -> None:
        if self.error is not None or not self.applicable:
            return
        try:
            self._tick(tick)
        except Exception as exc:  # noqa: BLE001 — the oracle must never disturb the trial
            self.error = f"{type(exc).__name__}: {exc}"

    def _tick(self, tick) -> None:
        t, robot = float(tick.t_s), self.robot
        if tick.started and tick.command.skill is not None:
            s = tick.command.skill
            self.skills.append((t, s.name, float(s.direction), float(s.intensity)))
        self._sync_skills()
        if tick.command is not None:
            self.commands.append((t, float(tick.command.vx), float(tick.command.vy)))
        if self.fixed is None and self.ttc is None:
            if ttc_s(self.obstacle, t, robot.true_base_position()) < ONSET_TTC_S:
                self.ttc = Onset(t, "ttc")
        running = robot.skills.plan.command.name if tick.skill_before and robot.skills.plan is not None else None
        for onset in (self.fixed, self.ttc, self.fallback):
            if onset is None:
                continue
            for delay in self.delays_s:
                key = (onset.rule, delay)
                if key not in self.snapshots and t >= onset.t_s + delay - _EPS_S:
                    command = robot.loco.command if getattr(robot, "command_delay", None) is not None \
                        else self._prev_command  # delayed: the latest that arrived (the fork's own is in flight)
                    self.snapshots[key] = Snapshot.capture(robot, command, running)
        self._prev_command = robot.loco.command.copy()

    def _sync_skills(self) -> None:
        """With an action (command) delay a skill starts when its request reaches the robot, after
        the tick that sent it (``tick.started`` never says so): the robot's own log of the skills
        it started, with their start times, is the record then."""
        if getattr(self.robot, "command_delay", None) is None:
            return
        log = self.robot.skill_log
        for t, s in log[self._skills_seen:]:
            self.skills.append((float(t), s.name, float(s.direction), float(s.intensity)))
        self._skills_seen = len(log)

    @property
    def onset(self) -> Onset | None:
        """The onset the trial is judged from (the TTC onset over the fallback when both exist)."""
        return self.fixed or self.ttc or self.fallback


def evaluate(robot, tap: ForkTap, pset: PrimitiveSet, *, contact_s: float | None = None,
             fallen_s: float | None = None) -> dict:
    """Roll every primitive of ``pset`` out of each of ``tap``'s forks on ``robot`` (after its
    mission) and return the trial's ``feasibility`` entry (JSON-safe; see ``aprebot eval``):
    ``contact_s``/``fallen_s`` are when the trial first touched an obstacle / fell (s; None:
    never): a fork after either is not dodgeable, with a ``reason``. The robot is left as found."""
    wall = time.perf_counter()
    out: dict = {"primitives": pset.name, "set_sha256": pset.sha256[:12], "applicable": tap.applicable,
                 "primary": tap.obstacle.kind}
    keys = [delay_key(d) for d in tap.delays_s]
    if not tap.applicable:
        out["reason"] = f"the primary obstacle ({tap.obstacle.kind}) does not move"
        out["delays"] = {k: {"dodgeable": False, "by": [], "reason": out["reason"]} for k in keys}
        return out
    tap._sync_skills()  # a skill the last tick's command started
    onset = tap.onset
    out.update(onset=onset.rule, threat=onset.threat, fork_s=round(onset.t_s, 4))
    out["chosen"], skill = response_family(tap.skills, tap.commands, onset.t_s, pset)
    if skill is not None:
        out["chosen_skill"] = skill
    if tap.error:  # its snapshots are incomplete: no figure rather than a wrong one
        raise RuntimeError(f"the dodgeability oracle's fork tap failed during the mission: {tap.error}")
    end = Snapshot.capture(robot)
    delays = {}
    try:
        for delay, key in zip(tap.delays_s, keys):
            delays[key] = _fork(robot, tap, pset, tap.snapshots.get((onset.rule, delay)), onset.t_s + delay,
                                contact_s, fallen_s, mission_end_s=end.t_s)
    finally:
        end.restore(robot)
    out["delays"] = delays
    out["wall_s"] = round(time.perf_counter() - wall, 3)
    return out


def _fork(robot, tap: ForkTap, pset: PrimitiveSet, snap: Snapshot | None, t_fork: float,
          contact_s: float | None, fallen_s: float | None, mission_end_s: float) -> dict:
    """One delay's entry: every primitive from ``snap`` (None: the mission ended, at
    ``mission_end_s``, before ``t_fork``), each rolled out at most to the trial's scripted end."""
    t_at = t_fork if snap is None else snap.t_s
    reason = None
    if contact_s is not None and contact_s < t_at - _EPS_S:
        reason = f"contact before the fork (t = {contact_s:.2f} s)"
    elif fallen_s is not None and fallen_s < t_at - _EPS_S:
        reason = f"the robot fell before the fork (t = {fallen_s:.2f} s)"
    elif snap is None:
        reason = f"the trial ended (t = {mission_end_s:.2f} s) before the fork (t = {t_fork:.2f} s)"
    row: dict = {"t_s": round(t_at, 4)}
    if reason is not None:
        row.update(dodgeable=False, by=[], reason=reason)
        return row
    t_end, dt = float(tap.trial.duration_s), robot.control_period_s
    base = snap.data.xpos[robot.go2.base_body_id].copy()
    t_c = closest_approach_s(tap.obstacle, base, snap.t_s, max(t_end, snap.t_s + dt), dt)
    t_pass = max(t_c, snap.t_s) + TAIL_S
    results = [rollout(robot, snap, p, tap.primary, t_pass, t_end) for p in pset.primitives]
    by = [r for r in results if r.dodged]
    best = max(by or results, key=lambda r: r.clearance_m)  # without a dodge: how near the nearest miss came
    families = sorted({primitive_family(p) for p, r in zip(pset.primitives, results) if r.dodged})
    row.update(dodgeable=bool(by), by=[r.name for r in by], by_family=families, best=best.name if by else None,
               best_clearance_m=round(best.clearance_m, 4), hit=sum(r.hit for r in results),
               fell=[r.name for r in results if r.fell], ticks=sum(r.ticks for r in results))
    if snap.skill is not None:
        row["skill_at_fork"] = snap.skill
    return row


def outcome(delay_row: dict, chosen: str | None, success: bool) -> str:
    """What a trial's result means at one delay: ``won``; or, lost, ``not_dodgeable`` (no
    reference motion survives), ``wrong_choice`` (some do, none of the controller's response,
    :func:`response_family`) or ``execution`` (a reference motion of the kind it chose
    survives — the skill and side, or the walking direction, or standing —: the choice was
    right, its execution too weak, late or unlucky)."""
    if success:
        return "won"
    if not delay_row.get("dodgeable"):
        return "not_dodgeable"
    return "execution" if chosen in delay_row.get("by_family", ()) else "wrong_choice"

