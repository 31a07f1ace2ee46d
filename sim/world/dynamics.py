"""Perturbations of the simulated Go2's dynamics and sensor timing (``aprebot run/eval --dynamics SPEC``).

A :class:`DynamicsSpec` is parsed from text such as
``friction=0.4,payload_kg=3,motor_strength=0.8,action_delay_s=0.04,camera_latency_s=0.14,odom_latency_s=0.045``
(or ``joint_delay_s=0.02``; any subset; the empty text is none). The nominal values are declared once, as the config section
``sim_dynamics`` (:mod:`aprebot_sim.settings`: all at "no perturbation" by default, so an overlay
or ``--set sim_dynamics.friction=0.4`` sets them too); the spec text is the shorthand that sets
them for one run or campaign (:meth:`DynamicsSpec.effective`: the spec's keys over the config's).
They are scenario-independent: the same robot under every scenario, and the controller
(``aprebot``) never knows one is there. One trial's :class:`aprebot_sim.backend.SimRobot` applies them:

- ``friction``: every contact between the robot and the floor has this sliding friction
  coefficient (its torsional and rolling friction, its condim and solver parameters stay the
  model's). MuJoCo takes a contact's friction from the geom of higher ``priority``, the
  element-wise maximum of the two at equal priority: the feet (priority 1) get sliding friction
  F, the floor F, and the robot's other collision primitives (priority 0, 0.6) min(own, F), so
  max(min(own, F), F) = F against the floor. Obstacles never touch the floor (they are mocap or
  static bodies, which MuJoCo never tests against each other) and keep their own friction
  (1.0): a primitive's contact with one keeps max(min(own, F), 1.0) = 1.0, as nominal; a foot's
  (priority 1) takes F. ``friction=0`` in the config means "the model's own" (0.786 at the feet).
- ``payload_kg``: a solid box of M kg (:data:`PAYLOAD_SIZE_M`) strapped on top of the trunk,
  centred over the trunk frame's origin, resting on the real-size trunk's top (its body hull's,
  else the collision box's): the base body's mass, centre of mass and inertia become those of
  base + payload (parallel-axis theorem, principal axes re-derived), and the model's derived
  quantities are recomputed (``mj_setConst``). The payload adds no geom: the sensors do not see
  it and nothing collides with it.
- ``motor_strength``: every joint motor's torque scaled by S: the PD servo's gains (kp, kd), its
  force limit (stall torque) and the motor's back-EMF k alike (the torque–speed line keeps its
  no-load speed), so τ = S·τ_nominal for every state and target. A skill's gains
  (:class:`aprebot_sim.world.skill_player.SkillPlayer` ``strength``) and an outside low-level
  controller's are scaled the same way.
- ``action_delay_s``: every command the controller sends (:meth:`aprebot_sim.backend.SimRobot.send`:
  the twist and any skill request) reaches the robot D s late — the command path of a real Go2
  (DDS, the bridge), whose joint loop runs onboard: :class:`CommandDelay`, a FIFO of (send time,
  command), each command applied, in order, none lost or merged, at the first control tick at
  or after its send time + D. Commands are sent at the ticks, so this is exact for multiples of
  the 20 ms control period (0.02 s: the next tick; 0.04 s: two ticks later) and rounds any other
  D up to whole ticks. The robot-side command watchdog is fed when a command arrives, a skill
  request arriving while a skill runs is refused as without the delay, and an outside low-level
  controller's joint commands (``SimRobot.set_joint_command``) are not delayed by it (they are
  ``joint_delay_s``'s). Until the first command arrives the robot stands, as before any command.
- ``joint_delay_s``: the joint commands (servo targets and gains: the walking policy's and the
  skills' alike, an outside low-level controller's too) reach the servos D s late:
  :class:`JointDelay`, a FIFO at the physics-step granularity (2.5 ms; D rounded to whole steps,
  so exact for multiples of 2.5 ms, which include every multiple of the 20 ms control period).
  During the first D s the servos hold the standing pose they were reset to. The walking policy
  was not trained for it: it falls with 20 ms while just walking, and with 40 ms (``docs/simulator.md``).
- ``camera_latency_s``: every RGB-D frame reaches the controller L s after capture, with its
  capture stamp (a latency queue, :class:`aprebot_sim.sensors.faults.Delay`, released at the
  control ticks: exact for multiples of 20 ms; 0.14 s is 7 ticks).
- ``odom_latency_s``: every odometry sample reaches the controller L s late, with its stamp. The
  sample is measured at the physics substep L before a control tick (exact for multiples of
  2.5 ms: 0.045 s is 18 substeps), so at each tick the controller's newest sample is exactly L
  old, as with a fast odometry stream; before the first delayed one is due the controller keeps
  the one measured when the trial started.

The sensor latencies are the robot's own, upstream of any injected sensor fault
(:mod:`aprebot_sim.sensors.faults`): a fault's ``latency_s`` adds to them. Every perturbation is
applied to the trial's own copy of the compiled model (:func:`aprebot_sim.world.scene.build_world`
hands out copies; its cache keeps the nominal model), so no cache ever holds a perturbed model,
and with no perturbation nothing is touched: every float stays the nominal path's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from aprebot_sim.world.spec_text import SpecText, parse_pairs

# mujoco is imported where the model is touched, never at import: the spec and its error are read
# by the CLI's error handling, which must not need a working MuJoCo (a bad MUJOCO_GL is its own error)

__all__ = ["DynamicsSpec", "DynamicsSpecError", "DYNAMICS_KEYS", "DYNAMICS_SECTION", "PAYLOAD_SIZE_M",
           "perturb_model", "payload_inertia", "JointDelay", "CommandDelay"]

#: The config section that declares the nominal values (:mod:`aprebot_sim.settings`).
DYNAMICS_SECTION = "sim_dynamics"
#: The payload's box, (length x, width y, height z) m: a 3 kg battery or compute box's size.
PAYLOAD_SIZE_M = (0.20, 0.15, 0.06)


class DynamicsSpecError(ValueError):
    """A dynamics spec that cannot be used: one line naming the key or value."""


#: Each key's allowed range: (low, high, low included?); high is always included.
_RANGES = {
    "friction": (0.0, 3.0, False),
    "payload_kg": (0.0, 15.0, True),
    "motor_strength": (0.0, 2.0, False),
    "action_delay_s": (0.0, 0.2, True),
    "joint_delay_s": (0.0, 0.2, True),
    "camera_latency_s": (0.0, 1.0, True),
    "odom_latency_s": (0.0, 1.0, True),
}


def _allowed(key: str) -> str:
    lo, hi, lo_in = _RANGES[key]
    return f"{lo:g} {'<=' if lo_in else '<'} {key} <= {hi:g}"


@dataclass(frozen=True)
class DynamicsSpec(SpecText):
    """The dynamics perturbation of a trial (defaults: none). ``friction``: the robot's sliding
    friction against the floor, (0, 3] (0: the model's own); ``payload_kg``: a payload on the
    trunk (kg), [0, 15]; ``motor_strength``: factor on every joint motor's torque, (0, 2];
    ``action_delay_s``: the controller's commands (twist, skill request) reach the robot this
    late (s), [0, 0.2]; ``joint_delay_s``: joint commands reach the servos this late (s), [0, 0.2];
    ``camera_latency_s``, ``odom_latency_s``: that sensor's output reaches the controller this
    late (s), [0, 1]. Out-of-range or non-finite values raise :class:`DynamicsSpecError`."""

    friction: float = 0.0
    payload_kg: float = 0.0
    motor_strength: float = 1.0
    action_delay_s: float = 0.0
    joint_delay_s: float = 0.0
    camera_latency_s: float = 0.0
    odom_latency_s: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise DynamicsSpecError(f"--dynamics: {f.name}={v!r} is not a number (allowed: {_allowed(f.name)})")
            lo, hi, lo_in = _RANGES[f.name]
            nominal = v == f.default  # friction 0: the model's own
            if not math.isfinite(v) or (not nominal and (v > hi or v < lo or (v == lo and not lo_in))):
                raise DynamicsSpecError(f"--dynamics: {f.name}={v:g} is out of range (allowed: {_allowed(f.name)})")
            object.__setattr__(self, f.name, float(v))

    @staticmethod
    def parse(text: str) -> "DynamicsSpec":
        """The spec of ``KEY=VALUE[,KEY=VALUE...]`` (blank: none). Unknown keys, a missing '=',
        a key given twice, a value that is not a finite number or is out of its range (an
        explicit ``friction=0`` too) each raise :class:`DynamicsSpecError` with one line naming
        the key and value."""
        vals = parse_pairs(text, DYNAMICS_KEYS, _allowed, DynamicsSpecError, "--dynamics")
        if vals.get("friction") == 0.0:
            raise DynamicsSpecError(f"--dynamics: friction=0 is out of range (allowed: {_allowed('friction')}; "
                                    "leave it out for the model's own)")
        return DynamicsSpec(**vals)

    @staticmethod
    def from_config(section) -> "DynamicsSpec":
        """The spec the config section ``sim_dynamics`` declares (an object with the keys as
        attributes, or a dict); range errors name the config key."""
        get = section.get if isinstance(section, dict) else lambda k, d: getattr(section, k, d)
        try:
            return DynamicsSpec(**{f.name: get(f.name, f.default) for f in fields(DynamicsSpec)})
        except DynamicsSpecError as exc:
            raise DynamicsSpecError(str(exc).replace("--dynamics: ", f"{DYNAMICS_SECTION}.", 1)) from None

    @staticmethod
    def effective(config, spec=None) -> "DynamicsSpec":
        """What a trial runs with: the config's ``sim_dynamics`` (nominal without the section)
        with the changed keys of ``spec`` (a spec, its text or None) over them."""
        base = DynamicsSpec.from_config(getattr(config, DYNAMICS_SECTION, None) or {})
        over = spec if isinstance(spec, DynamicsSpec) else DynamicsSpec.parse(spec or "")
        return DynamicsSpec(**{**base.values(), **over.changed()})

    def values(self) -> dict:
        """Every key with its value, in field order."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __bool__(self) -> bool:
        return bool(self.changed())


DYNAMICS_KEYS = tuple(f.name for f in fields(DynamicsSpec))


# -- the model ------------------------------------------------------------------------------

def payload_inertia(mass_kg: float, size_m=PAYLOAD_SIZE_M) -> np.ndarray:
    """The principal moments (3,) kg·m² of a solid box of ``mass_kg`` and ``size_m`` (x, y, z) m
    about its centre."""
    a, b, c = (float(s) for s in size_m)
    return mass_kg / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])


def _body_inertia_tensor(model: mujoco.MjModel, body: int) -> np.ndarray:
    """The body's inertia tensor (3, 3) kg·m² about its centre of mass, in the body frame."""
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.body_iquat[body])
    R = R.reshape(3, 3)
    return R @ np.diag(model.body_inertia[body]) @ R.T


def _shift(mass: float, d: np.ndarray) -> np.ndarray:
    """The parallel-axis term m·(|d|²·E − d·dᵀ) (3, 3) kg·m²."""
    return mass * (float(d @ d) * np.eye(3) - np.outer(d, d))


def _trunk_top_z_m(model: mujoco.MjModel, go2) -> float:
    """The height (m, body frame) of the trunk's top: its body hull's highest vertex, else the
    highest point of the base body's collision geoms' bounding boxes."""
    import mujoco

    from aprebot_sim.world.go2 import BASE_BODY, HULL_PREFIX

    base = go2.base_body_id
    hulls = [g for g in np.flatnonzero(model.geom_bodyid == base) if model.geom(int(g)).name == HULL_PREFIX + BASE_BODY]
    if hulls:
        mesh = int(model.geom_dataid[hulls[0]])
        a, n = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[hulls[0]])
        verts = model.mesh_vert[a:a + n].astype(float) @ R.reshape(3, 3).T + model.geom_pos[hulls[0]]
        return float(verts[:, 2].max())
    boxes = [g for g in np.flatnonzero(model.geom_bodyid == base) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    return max(float(model.geom_pos[g, 2] + model.geom_size[g, 2]) for g in boxes) if boxes else 0.0


def _apply_payload(model: mujoco.MjModel, go2, mass_kg: float) -> dict:
    import mujoco

    b = go2.base_body_id
    m0, c0 = float(model.body_mass[b]), model.body_ipos[b].copy()
    top = _trunk_top_z_m(model, go2)
    p = np.array([0.0, 0.0, top + 0.5 * PAYLOAD_SIZE_M[2]])  # the payload's centre, body frame
    mass = m0 + mass_kg
    c = (m0 * c0 + mass_kg * p) / mass
    inertia = (_body_inertia_tensor(model, b) + _shift(m0, c0 - c)
               + np.diag(payload_inertia(mass_kg)) + _shift(mass_kg, p - c))
    moments, axes = np.linalg.eigh(0.5 * (inertia + inertia.T))
    if np.linalg.det(axes) < 0:  # a rotation, not a reflection
        axes[:, 2] = -axes[:, 2]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).reshape(9))
    model.body_mass[b] = mass
    model.body_ipos[b] = c
    model.body_iquat[b] = quat
    model.body_inertia[b] = moments
    return {"payload_com_m": [round(float(x), 5) for x in p], "base_mass_kg": round(mass, 5)}


def _apply_friction(model: mujoco.MjModel, go2, friction: float) -> dict:
    from aprebot_sim.world.go2 import FLOOR_GEOM

    floor = model.geom(FLOOR_GEOM).id
    fc, fa, fp = int(model.geom_contype[floor]), int(model.geom_conaffinity[floor]), int(model.geom_priority[floor])
    model.geom_friction[floor, 0] = friction
    for g in sorted(go2.robot_geom_ids):
        if not ((int(model.geom_contype[g]) & fa) or (int(model.geom_conaffinity[g]) & fc)):
            continue  # never meets the floor (the body hulls)
        prio = int(model.geom_priority[g])
        if prio > fp:  # its own friction is the contact's
            model.geom_friction[g, 0] = friction
        elif prio == fp:  # the maximum of the two is: never above the floor's
            model.geom_friction[g, 0] = min(float(model.geom_friction[g, 0]), friction)
    return {}


def _apply_strength(model: mujoco.MjModel, go2, s: float) -> dict:
    ids, dofs = go2.actuator_ids, go2.dof_adr
    k = (model.actuator_user[ids, 0].copy() if model.nuser_actuator >= 1 else np.zeros(len(ids)))
    model.actuator_gainprm[ids, 0] *= s
    model.actuator_biasprm[ids, :3] *= s  # kp and (kd − k): the PD law and the back-EMF term
    model.actuator_forcerange[ids] *= s  # the stall torque
    if model.nuser_actuator >= 1:
        model.actuator_user[ids, 0] = k * s
    model.dof_damping[dofs] += (s - 1.0) * k  # the joint's passive part of the back-EMF: S·k
    return {}


def perturb_model(model: mujoco.MjModel, spec: DynamicsSpec) -> dict:
    """Apply ``spec``'s friction, payload and motor strength to ``model`` in place — a trial's own
    copy, never a cached one — and recompute its derived quantities (``mj_setConst``). Returns
    what was derived (``payload_com_m`` (3,) m body frame, ``base_mass_kg``), {} for none; a
    spec without these changes leaves the model untouched. The delays are not model fields:
    :class:`JointDelay`, :class:`CommandDelay` and the robot's sensor queues."""
    import mujoco

    from aprebot_sim.world.go2 import Go2

    if not (spec.friction > 0.0 or spec.payload_kg > 0.0 or spec.motor_strength != 1.0):
        return {}
    go2 = Go2(model)
    out: dict = {}
    if spec.friction > 0.0:
        out.update(_apply_friction(model, go2, spec.friction))
    if spec.payload_kg > 0.0:
        out.update(_apply_payload(model, go2, spec.payload_kg))
    if spec.motor_strength != 1.0:
        out.update(_apply_strength(model, go2, spec.motor_strength))
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return out


class JointDelay:
    """Joint commands reaching the servos ``delay_s`` late, at the physics-step granularity.

    Each control tick the commander :meth:`push` es what it asks of the servos (targets (12,)
    rad, gains: gainprm[0] (12,) and biasprm[0:3] (12, 3)); before each of the tick's physics
    substeps, :meth:`apply` writes into ``data.ctrl`` and the model's servo gains the command
    issued ``steps`` physics steps earlier (``steps`` = round(delay_s / timestep)): the command
    of a tick starting at t drives the steps starting at t + steps·timestep on. Before the first
    is due the servos keep what they held at :meth:`prime` (the reset pose)."""

    def __init__(self, model: mujoco.MjModel, go2, delay_s: float, substeps: int):
        self.model = model
        self.ids = go2.actuator_ids
        self.substeps = int(substeps)
        #: The delay in physics steps, and the delay it realises (s).
        self.steps = int(round(float(delay_s) / float(model.opt.timestep)))
        self.delay_s = self.steps * float(model.opt.timestep)
        self._queue: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._applied = None

    def _now(self, data) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m, ids = self.model, self.ids
        return (data.ctrl[ids].copy(), m.actuator_gainprm[ids, 0].copy(), m.actuator_biasprm[ids, :3].copy())

    def prime(self, data) -> None:
        """Start the line from what the servos hold now (``data.ctrl``, the model's gains)."""
        self._queue = [self._now(data)]
        self._applied = None

    def push(self, data, gain=None, bias=None) -> None:
        """This tick's command: ``data.ctrl``'s targets with ``gain`` (12,) and ``bias`` (12, 3)
        (default: the gains the model holds now)."""
        ctrl, g0, b0 = self._now(data)
        n = len(self.ids)
        g = g0 if gain is None else np.broadcast_to(np.asarray(gain, dtype=float), (n,)).copy()
        b = b0 if bias is None else np.broadcast_to(np.asarray(bias, dtype=float), (n, 3)).copy()
        self._queue.append((ctrl, g, b))
        keep = self.steps // self.substeps + 2
        if len(self._queue) > keep:
            del self._queue[:len(self._queue) - keep]
        self._applied = None

    def state(self) -> tuple:
        """The commands in the line (oldest first), copied: what :meth:`restore` puts back."""
        return tuple(tuple(x.copy() for x in item) for item in self._queue)

    def restore(self, state: tuple) -> None:
        """Put back the commands of :meth:`state` (a snapshot's: the oracle's rollouts)."""
        self._queue = [tuple(x.copy() for x in item) for item in state]
        self._applied = None

    def apply(self, data, substep: int) -> None:
        """Before physics substep ``substep`` (0-based) of the tick whose command was pushed last:
        the command due then into ``data.ctrl`` and the servo gains."""
        back = -((int(substep) - self.steps) // self.substeps)  # ceil((steps − j) / n) ticks back, ≥ 0
        idx = max(0, len(self._queue) - 1 - back)
        if idx == self._applied:
            return
        ctrl, g, b = self._queue[idx]
        m, ids = self.model, self.ids
        data.ctrl[ids] = ctrl
        m.actuator_gainprm[ids, 0] = g
        m.actuator_biasprm[ids, :3] = b
        self._applied = idx


class CommandDelay:
    """The controller's commands reaching the robot ``delay_s`` late, at the control-tick granularity.

    :meth:`push` queues a command with its send time (s, trial clock); :meth:`due` hands back, in
    send order, every command whose send time + ``delay_s`` has come by a tick's start (1 µs
    tolerance for the clock's float sums): each is applied at the first control tick at or after
    send + ``delay_s``. Nothing is dropped or merged: several commands sent between two ticks
    arrive together, in order. ``delay_s`` is what it realises for commands sent at the ticks
    (``period_s`` apart): ``delay_s`` rounded up to whole ticks."""

    #: The tolerance (s) of "at or after": the trial clock is a running float sum of ticks.
    EPS_S = 1e-6

    def __init__(self, delay_s: float, period_s: float):
        self.requested_s = float(delay_s)
        self.period_s = float(period_s)
        #: The delay it realises for commands sent at the ticks (s): whole control periods.
        self.ticks = int(math.ceil(self.requested_s / self.period_s - self.EPS_S / self.period_s))
        self.delay_s = self.ticks * self.period_s
        self._queue: list[tuple[float, object]] = []

    def __len__(self) -> int:
        return len(self._queue)

    def push(self, t_s: float, command) -> None:
        """``command`` sent at ``t_s`` (s)."""
        self._queue.append((float(t_s), command))

    def due(self, t_s: float) -> list:
        """The commands due by ``t_s`` (s), oldest first, taken out of the line."""
        q, n = self._queue, 0
        while n < len(q) and q[n][0] + self.requested_s <= t_s + self.EPS_S:
            n += 1
        out = [c for _, c in q[:n]]
        del q[:n]
        return out

    def state(self) -> tuple:
        """The commands in flight, (send time s, command) oldest first: what :meth:`restore` puts
        back (commands are immutable: :class:`aprebot.core.frames.VelocityCommand`)."""
        return tuple(self._queue)

    def restore(self, state: tuple) -> None:
        """Put back the commands of :meth:`state` (a snapshot's)."""
        self._queue = list(state)

    def clear(self) -> None:
        """Drop every command in flight."""
        self._queue = []
