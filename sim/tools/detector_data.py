"""Labelled images for the 2-D object detector, rendered in the simulator.

Each image is a random scene of the project's own world (:func:`aprebot_sim.world.scene.build_world`: the Go2
with its ``rgbd`` camera, scripted humans, balls and sticks, static boxes) seen through the
robot's camera (:class:`aprebot_sim.sensors.camera.RGBDCamera`). One compiled world holds a pool of obstacles;
every image re-poses them (mocap bodies, and the boxes' body poses), resizes and recolours their
geoms, moves the robot, jitters the camera as a walking robot's and changes the light, then
renders colour and segmentation. A label is the tight box of the **visible** pixels of one
obstacle in the segmentation image, so occlusion and truncation at the image border are what the
renderer drew. Static boxes are distractors and get no label.

Randomised per image: 0–4 labelled obstacles (some images have none); distance 0.4–8 m from
the camera; bearing across and slightly beyond the field of view; humans 1.5–1.9 m tall of
radius 0.2–0.3 m (slightly tilted); balls of radius 0.06–0.15 m rolling or in the air; sticks
of radius 0.015–0.03 m and length 1–2 m, tip at leg or body height, pointing anywhere (end-on
included), pitched up to ±25°; the obstacles' default colours (:mod:`aprebot_sim.actors.obstacles`) jittered or
replaced by random ones; 0–5 boxes (crates, walls, poles, slabs); the floor's tint; the light's
direction, diffuse and ambient parts and the headlight; the body's height 0.27–0.36 m, pitch
and roll. Images are the config's camera size (424×240), every fifth shard 640×480 at the same
horizontal field of view.

Motion blur (the ``'flight'`` variant, :data:`VARIANTS`): 1–3 balls at 3–8 m/s, most 2–7 m away
(in the air, thrown at the robot or any way, or rolling), a stick translating at 0.5–3 m/s (a
poke along its shaft or any way), sometimes a standing person, seen over an RGB exposure of
4–25 ms (:data:`EXPOSURE_S`, log-uniform). The image is the mean of renders at evenly spread
moments of the exposure, as many as keep the fastest mover's image within
:data:`BLUR_STEP_PX` of one render to the next (:meth:`SceneRenderer.exposure_offsets`): the
smear along each mover's image velocity, the background showing through its faint ends, as an
exposing sensor records it (the D435's rolling shutter is left out). A mover's label is the box
of all its visible pixels over the exposure. Its image ``i`` of split ``s`` is drawn from
``default_rng([seed, s, i, 1])``.

A data set is a folder: ``meta.json`` (generator version, seed, split, class names, image sizes)
and compressed ``shard-AAAAAA-BBBBBB.npz`` files, each holding images A..B−1 of one size:
``images`` (n, H, W, 3) uint8 RGB; per box ``boxes`` (m, 4) float32 (x1, y1, x2, y2) px, pixel
edges (pixel i spans [i, i + 1)); ``classes`` (m,) int64 index into ``meta['classes']``;
``image`` (m,) int32 index of the box's image in the shard; ``pixels`` (m,) int32 visible
pixel count; ``distance_m`` (m,) float32 camera-to-reference-point distance. Image ``i`` of
split ``s`` is drawn from ``numpy.random.default_rng([seed, s, i])``: the same whatever the
image count, so a larger set reuses the shards of a smaller one, and the splits never share a
stream (training is split 0, the held-out set split 1).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from aprebot.core.frames import SensorRig

from aprebot.core.transforms import Transform
from aprebot_sim.sensors.camera import RGBDCamera
from aprebot_sim.world.go2 import DEFAULT_POSE_RAD, FLOOR_MATERIAL, TOP_LIGHT, Go2
from aprebot_sim.actors.obstacles import Ball, Human, Static, Stick
from aprebot_sim.scenarios.catalog import RobotStart, Trial
from aprebot_sim.world.scene import OBSTACLE_PREFIX, RGBD_CAMERA, build_world

__all__ = ["CLASSES", "GENERATOR_VERSION", "FLIGHT_VERSION", "VARIANTS", "EXPOSURE_S", "SHARD_IMAGES", "BIG_EVERY",
           "BIG_WH", "Placed", "Scene", "SceneRenderer", "render_dataset", "shard_ranges"]

CLASSES = ("human", "ball", "stick")  #: label classes, in class-index order
GENERATOR_VERSION = 1  #: bump when the scene distribution changes: old shards are then re-rendered
FLIGHT_VERSION = 1  #: the same for the 'flight' variant's distribution
#: scene distributions: '' the default one; 'flight' fast movers smeared over the exposure
VARIANTS = ("", "flight")
#: 'flight' RGB exposure range (s), log-uniform: the D435's RGB sensor under auto exposure, from a
#: bright room (~4 ms) to a dim one (~25 ms; at most a frame, 33 ms, at 30 Hz)
EXPOSURE_S = (0.004, 0.025)
BLUR_STEP_PX = 1.5  #: a mover steps at most this far (px) between the renders averaged over an exposure
MAX_SUBFRAMES = 16  #: at most this many renders an image
SHARD_IMAGES = 200  #: images per shard
BIG_EVERY = 5  #: every BIG_EVERY-th shard (index k with k % BIG_EVERY == BIG_EVERY - 1) is 640×480
BIG_WH = (640, 480)
POOL = {"human": 4, "ball": 4, "stick": 4, "static": 5}  #: obstacles the world holds
_PARK = np.array([500.0, 500.0, -200.0])  # unused obstacles wait here, beyond the far plane

_HUMAN_RGBA = Human.__dataclass_fields__["rgba"].default
_BALL_RGBA = Ball.__dataclass_fields__["rgba"].default
_STICK_RGBA = Stick.__dataclass_fields__["rgba"].default
_STATIC_RGBA = Static.__dataclass_fields__["rgba"].default


def _quat_mul(a, b) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return out


def _axis_quat(axis, angle: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    return np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis]


def _pool_trial() -> Trial:
    """A trial holding the obstacle pool (placed anywhere: every image re-poses them)."""
    obstacles, oid = [], 1
    for _ in range(POOL["human"]):
        obstacles.append(Human(id=oid, start_xy_m=(100.0 + oid, 0.0), aim_xy_m=(101.0 + oid, 0.0), speed_m_s=1.0))
        oid += 1
    for _ in range(POOL["ball"]):
        obstacles.append(Ball(id=oid, start_m=(100.0 + oid, 0.0, 1.0), aim_m=(101.0 + oid, 0.0, 1.0), speed_m_s=5.0))
        oid += 1
    for _ in range(POOL["stick"]):
        obstacles.append(Stick(id=oid, start_xy_m=(100.0 + oid, 0.0), aim_xy_m=(101.0 + oid, 0.0), height_m=0.4,
                               speed_m_s=1.0, length_m=1.5))
        oid += 1
    for _ in range(POOL["static"]):
        obstacles.append(Static(id=oid, role="clutter", center_m=(100.0 + oid, 5.0, 0.5), size_m=(1.0, 1.0, 1.0)))
        oid += 1
    return Trial("detector_data", 0, 1.0, RobotStart(0.0, 0.0, 0.0), obstacles, 1, "front", 0.0,
                 {o.id: {} for o in obstacles})


def _jitter_rgba(rng, base, spread: float) -> list[float]:
    c = np.clip(np.asarray(base[:3]) + rng.uniform(-spread, spread, 3), 0.02, 1.0)
    return [*c.tolist(), 1.0]


def _random_rgba(rng) -> list[float]:
    """A random colour: hue anywhere, saturation and value spread (greys included; none so
    dark that it vanishes against the black background above the horizon)."""
    h, s, v = rng.uniform(0, 1), rng.uniform(0.0, 0.9), rng.uniform(0.3, 1.0)
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return [*rgb, 1.0]


def _segment_distance(p, a, b) -> float:
    """Distance from point ``p`` to segment ``a``–``b`` (m)."""
    ab, ap = b - a, p - a
    t = float(np.clip(np.dot(ap, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


@dataclass(frozen=True)
class Placed:
    """One obstacle of a scene: its ``kind`` ('human', 'ball', 'stick' are labelled, 'static'
    is not), body pose ``pos`` (m, W) and ``quat`` (w, x, y, z), and its one geom's MuJoCo
    ``size``, body-frame ``geom_pos`` and ``rgba``; ``distance_m`` from the camera (labels)."""

    kind: str
    pos: tuple
    quat: tuple = (1.0, 0.0, 0.0, 0.0)
    size: tuple = (0.1, 0.0, 0.0)
    geom_pos: tuple = (0.0, 0.0, 0.0)
    rgba: tuple = (0.6, 0.6, 0.6, 1.0)
    distance_m: float = 0.0
    velocity: tuple = (0.0, 0.0, 0.0)  # m/s in W over the exposure (motion blur)

    def at(self, dt_s: float) -> tuple:
        """The body position (m, W) ``dt_s`` s from mid-exposure (straight motion: over an exposure
        of at most ~30 ms gravity moves a ball by < 5 mm)."""
        return tuple(float(p + v * dt_s) for p, v in zip(self.pos, self.velocity))

    @staticmethod
    def human(xy, height_m: float = 1.7, radius_m: float = 0.25, rgba=_HUMAN_RGBA, yaw_rad: float = 0.0,
              tilt_rad: float = 0.0, distance_m: float = 0.0) -> "Placed":
        """A standing person (a capsule on the floor), like :class:`aprebot_sim.actors.obstacles.Human`."""
        q = _quat_mul(_axis_quat((0, 0, 1), yaw_rad), _axis_quat((1, 0, 0), tilt_rad))
        return Placed("human", (float(xy[0]), float(xy[1]), height_m / 2), tuple(q),
                      (radius_m, height_m / 2 - radius_m, 0.0), (0.0, 0.0, 0.0), tuple(rgba), distance_m)

    @staticmethod
    def ball(center, radius_m: float = 0.11, rgba=_BALL_RGBA, distance_m: float = 0.0,
             velocity=(0.0, 0.0, 0.0)) -> "Placed":
        """A ball centred at ``center`` (m, W) moving at ``velocity`` (m/s, W) during the exposure."""
        return Placed("ball", tuple(float(v) for v in center), (1.0, 0.0, 0.0, 0.0), (radius_m, 0.0, 0.0),
                      (0.0, 0.0, 0.0), tuple(rgba), distance_m, tuple(float(v) for v in velocity))

    @staticmethod
    def stick(tip, heading_rad: float, pitch_rad: float = 0.0, length_m: float = 1.2, radius_m: float = 0.02,
              rgba=_STICK_RGBA, distance_m: float = 0.0, velocity=(0.0, 0.0, 0.0)) -> "Placed":
        """A pole whose tip is at ``tip`` pointing along ``heading_rad`` (yaw, W), tip lowered
        by ``pitch_rad``; the shaft trails behind the tip, like :class:`aprebot_sim.actors.obstacles.Stick`;
        it translates at ``velocity`` (m/s, W) during the exposure."""
        q = _quat_mul(_axis_quat((0, 0, 1), heading_rad), _axis_quat((0, 1, 0), pitch_rad))
        return Placed("stick", tuple(float(v) for v in tip), tuple(q), (radius_m, length_m / 2, 0.0),
                      (-length_m / 2, 0.0, 0.0), tuple(rgba), distance_m, tuple(float(v) for v in velocity))

    @staticmethod
    def box(center_xy, size_m, yaw_rad: float = 0.0, rgba=_STATIC_RGBA) -> "Placed":
        """A static box of full extents ``size_m`` standing on the floor (a distractor)."""
        size = np.asarray(size_m, dtype=float)
        return Placed("static", (float(center_xy[0]), float(center_xy[1]), size[2] / 2),
                      tuple(_axis_quat((0, 0, 1), yaw_rad)), tuple(size / 2), (0.0, 0.0, 0.0), tuple(rgba))


@dataclass(frozen=True)
class Scene:
    """What one image shows: the robot's base pose (m, W; quat w, x, y, z) and joint angles
    (policy order), the obstacles, the light, the image size (``big``: 640×480) and the RGB
    exposure time (s; 0: a still image)."""

    base_pos: tuple = (0.0, 0.0, 0.32)
    base_quat: tuple = (1.0, 0.0, 0.0, 0.0)
    joints: tuple = tuple(DEFAULT_POSE_RAD)
    objects: tuple = ()
    big: bool = False
    light_dir: tuple = (0.2, 0.3, -1.0)
    light_diffuse: tuple = (0.7, 0.7, 0.7)
    light_ambient: tuple = (0.3, 0.3, 0.3)
    light_specular: tuple = (0.3, 0.3, 0.3)
    headlight: tuple = (1, 0.1, 0.4)  # active, ambient, diffuse
    floor_rgba: tuple = (1.0, 1.0, 1.0, 1.0)
    exposure_s: float = 0.0  # RGB exposure (s): objects with a velocity are smeared over it


class SceneRenderer:
    """One compiled world with an obstacle pool and the robot's camera at both image sizes.
    :meth:`draw` samples the :class:`Scene` of image ``index`` of a seeded set, :meth:`render`
    draws a scene and labels it, :meth:`sample` does both."""

    def __init__(self, rig: SensorRig, seed: int = 0):
        self.rig = rig
        self.seed = int(seed)
        self.model, self.obstacles = build_world(_pool_trial(), rig, offscreen_wh=BIG_WH)
        m = self.model
        self.data = mujoco.MjData(m)
        self.go2 = Go2(m)
        self._kinds = [o.kind for o in self.obstacles]
        self._body = [m.body(f"{OBSTACLE_PREFIX}{o.id}").id for o in self.obstacles]
        self._geom = [int(m.body_geomadr[b]) for b in self._body]
        self._mocap = [int(m.body_mocapid[b]) for b in self._body]
        self._pool = {k: [i for i, kind in enumerate(self._kinds) if kind == k] for k in POOL}
        self._cam_id = m.camera(RGBD_CAMERA).id
        k = rig.intrinsics
        self.small_wh = (k.width, k.height)
        half_h = math.atan(math.tan(k.hfov_rad / 2) * BIG_WH[1] / BIG_WH[0])
        self._fovy = {False: math.degrees(k.vfov_rad), True: math.degrees(2 * half_h)}
        self._hfov = k.hfov_rad
        self._light = m.light(TOP_LIGHT).id
        self._floor_mat = m.material(FLOOR_MATERIAL).id
        self._cams: dict[bool, RGBDCamera] = {}

    def camera(self, big: bool) -> RGBDCamera:
        """The robot's camera at 424×240 (the rig's size) or, ``big``, 640×480 (same hfov)."""
        if big not in self._cams:
            self.model.cam_fovy[self._cam_id] = self._fovy[big]
            w, h = BIG_WH if big else self.small_wh
            self._cams[big] = RGBDCamera(self.model, RGBD_CAMERA, width=w, height=h, hole_fraction=0.0,
                                         depth_noise_coeff=0.0)
        return self._cams[big]

    def close(self) -> None:
        for cam in self._cams.values():
            cam.close()
        self._cams.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def camera_position(self, scene: Scene) -> np.ndarray:
        """The camera's optical centre (3,) m in W for the scene's base pose."""
        return np.asarray(Transform.from_pose(scene.base_pos, scene.base_quat).apply(self.rig.body_from_camera.t))

    # -- rendering -----------------------------------------------------------------------------

    def render(self, scene: Scene) -> tuple[np.ndarray, list[tuple]]:
        """Draw ``scene``: (H, W, 3) uint8 RGB and its labels, a list of (class index,
        (x1, y1, x2, y2) px, visible pixels, distance m), one per labelled obstacle in view.

        With an exposure and moving obstacles the image is the mean of :meth:`exposure_offsets`
        renders, each with the movers where they are at that moment (a box-shaped shutter), and
        a mover's label is the box of the union of its visible pixels in the first, middle and
        last of them (the whole smear)."""
        m, d = self.model, self.data
        a = self.go2.base_qpos_adr
        d.qpos[a:a + 3] = scene.base_pos
        d.qpos[a + 3:a + 7] = scene.base_quat
        d.qpos[self.go2.qpos_adr] = scene.joints
        d.mocap_pos[:] = _PARK
        d.mocap_quat[:] = (1.0, 0.0, 0.0, 0.0)
        for i in self._pool["static"]:
            m.body_pos[self._body[i]] = _PARK
        used = {k: 0 for k in POOL}
        labelled, movers = [], []
        for ob in scene.objects:
            pool = self._pool[ob.kind]
            if used[ob.kind] >= len(pool):
                raise ValueError(f"a scene holds at most {len(pool)} obstacles of kind {ob.kind!r}")
            i = pool[used[ob.kind]]
            used[ob.kind] += 1
            g = self._geom[i]
            m.geom_size[g] = ob.size
            m.geom_pos[g] = ob.geom_pos
            m.geom_rgba[g] = ob.rgba
            if ob.kind == "static":
                m.body_pos[self._body[i]] = ob.pos
                m.body_quat[self._body[i]] = ob.quat
            else:
                d.mocap_pos[self._mocap[i]] = ob.pos
                d.mocap_quat[self._mocap[i]] = ob.quat
                labelled.append((g, CLASSES.index(ob.kind), ob.distance_m))
                if any(ob.velocity):
                    movers.append((self._mocap[i], ob))
        light = self._light
        m.light_dir[light] = scene.light_dir
        m.light_diffuse[light] = scene.light_diffuse
        m.light_ambient[light] = scene.light_ambient
        m.light_specular[light] = scene.light_specular
        head = m.vis.headlight
        head.active = int(scene.headlight[0])
        head.ambient[:] = scene.headlight[1]
        head.diffuse[:] = scene.headlight[2]
        m.mat_rgba[self._floor_mat] = scene.floor_rgba
        camera = self.camera(scene.big)
        m.cam_fovy[self._cam_id] = self._fovy[scene.big]
        offsets = self.exposure_offsets(scene) if movers else [0.0]
        seg_at = {0, len(offsets) // 2, len(offsets) - 1}
        acc = None
        seen = {g: None for g, _, _ in labelled}
        for k, dt in enumerate(offsets):
            for mid, ob in movers:
                d.mocap_pos[mid] = ob.at(dt)
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            rgb = camera.render_rgb(d)
            if len(offsets) > 1:
                acc = rgb.astype(np.float32) if acc is None else acc + rgb
            if k in seg_at:
                seg = camera.render_segmentation(d)
                geom_id = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
                for g in seen:
                    mask = geom_id == g
                    seen[g] = mask if seen[g] is None else seen[g] | mask
        if acc is not None:
            rgb = np.clip(np.rint(acc / len(offsets)), 0, 255).astype(np.uint8)
        labels = []
        for g, c, dist in labelled:
            mask = seen[g]
            n = int(np.count_nonzero(mask))
            if not n:
                continue
            rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
            box = (float(cols[0]), float(rows[0]), float(cols[-1] + 1), float(rows[-1] + 1))
            labels.append((c, box, n, float(dist)))
        return rgb, labels

    def image_velocity(self, scene: Scene, ob: Placed) -> np.ndarray | None:
        """(2,) px/s: how fast the body point of ``ob`` (a ball's centre, a stick's tip) crosses
        the image at mid-exposure, or None when it is behind the camera."""
        k = self.camera(scene.big).intrinsics
        cam_from_world = Transform.from_pose(scene.base_pos, scene.base_quat).compose(
            self.rig.body_from_camera).inverse()
        h = 1e-3
        pc = cam_from_world.apply(np.array([ob.at(-h), ob.at(h)]))
        if (pc[:, 2] < 0.05).any():
            return None
        uv = k.project(pc)
        return (uv[1] - uv[0]) / (2 * h)

    def exposure_offsets(self, scene: Scene) -> list[float]:
        """Times (s, from mid-exposure) of the renders averaged into one image: K evenly spread
        over ``scene.exposure_s`` so that the fastest mover's image steps at most
        :data:`BLUR_STEP_PX` between renders (at most :data:`MAX_SUBFRAMES`); [0] when nothing
        moves by a pixel."""
        T = float(scene.exposure_s)
        if T <= 0.0:
            return [0.0]
        length = 0.0
        for ob in scene.objects:
            if ob.kind != "static" and any(ob.velocity):
                w = self.image_velocity(scene, ob)
                length = max(length, 0.0 if w is None else float(np.linalg.norm(w)) * T)
        if length < 1.0:
            return [0.0]
        n = int(min(MAX_SUBFRAMES, max(2, math.ceil(length / BLUR_STEP_PX))))
        return [((j + 0.5) / n - 0.5) * T for j in range(n)]

    def sample(self, index: int, split: int, big: bool, variant: str = "") -> tuple[np.ndarray, list[tuple]]:
        """Render image ``index`` of ``split`` (:meth:`draw`, then :meth:`render`)."""
        return self.render(self.draw(index, split, big, variant))

    # -- random scenes ---------------------------------------------------------------------------

    def draw(self, index: int, split: int, big: bool, variant: str = "") -> Scene:
        """The random scene of image ``index`` of ``split`` (seeded by ``[seed, split, index]``;
        the ``'flight'`` variant by ``[seed, split, index, 1]``: moving balls and sticks, see
        :data:`VARIANTS`)."""
        if variant not in VARIANTS:
            raise ValueError(f"unknown scene variant {variant!r} (choose one of {', '.join(map(repr, VARIANTS))})")
        key = [self.seed, int(split), int(index)] + ([1] if variant == "flight" else [])
        rng = np.random.default_rng(key)
        yaw = rng.uniform(-math.pi, math.pi)
        pitch = float(np.clip(rng.normal(0.0, 0.05), -0.12, 0.12))
        roll = float(np.clip(rng.normal(0.0, 0.04), -0.1, 0.1))
        q = _quat_mul(_axis_quat((0, 0, 1), yaw), _quat_mul(_axis_quat((0, 1, 0), pitch), _axis_quat((1, 0, 0), roll)))
        base = np.array([rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(0.27, 0.36)])
        joints = DEFAULT_POSE_RAD + rng.normal(0.0, 0.12, 12)
        cam = np.asarray(Transform.from_pose(base, q).apply(self.rig.body_from_camera.t))
        ctx = _Draw(rng, cam, yaw, base, self._hfov, math.radians(self._fovy[big]))
        exposure = 0.0
        if variant == "flight":
            objects = ctx.flight()
            exposure = math.exp(rng.uniform(math.log(EXPOSURE_S[0]), math.log(EXPOSURE_S[1])))
        else:
            n_obj = int(rng.choice(5, p=[0.1, 0.3, 0.25, 0.2, 0.15]))
            objects: list[Placed] = []
            for c in rng.choice(3, size=n_obj, p=[0.32, 0.32, 0.36]):
                kind = CLASSES[int(c)]
                for _ in range(8):  # a few tries to keep clear of the robot and the other obstacles
                    ob = getattr(ctx, kind)()
                    if ob is not None:
                        objects.append(ob)
                        break
        objects += ctx.statics(len(self._pool["static"]))
        el, az = rng.uniform(math.radians(25), math.radians(90)), rng.uniform(-math.pi, math.pi)
        tint = rng.uniform(0.9, 1.1, 3)
        grey = rng.uniform(0.45, 1.0)
        return Scene(
            base_pos=tuple(base), base_quat=tuple(q), joints=tuple(joints), objects=tuple(objects), big=big,
            light_dir=(math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)),
            light_diffuse=tuple(np.clip(rng.uniform(0.3, 0.9) * tint, 0, 1)),
            light_ambient=tuple(np.clip(rng.uniform(0.1, 0.45) * tint, 0, 1)),
            light_specular=tuple(np.full(3, rng.uniform(0.0, 0.4))),
            headlight=(int(rng.random() < 0.8), rng.uniform(0.0, 0.25), rng.uniform(0.0, 0.45)),
            floor_rgba=(*np.clip(grey * rng.uniform(0.9, 1.1, 3), 0, 1), 1.0), exposure_s=exposure)


class _Draw:
    """Random obstacle placements around one camera pose (see the module docstring)."""

    def __init__(self, rng, cam, yaw, base, hfov, vfov):
        self.rng, self.cam, self.yaw, self.base, self.hfov, self.vfov = rng, cam, yaw, base, hfov, vfov
        self.taken: list[tuple[np.ndarray, float]] = []  # (xy, footprint radius) of what is placed

    def _where(self, dist=None, bearing=None):
        """A floor point at ``dist`` m and ``bearing`` rad (left +) from the camera heading."""
        rng = self.rng
        if dist is None:
            dist = rng.uniform(0.4, 8.0) if rng.random() < 0.5 else math.exp(rng.uniform(math.log(0.4), math.log(8.0)))
        if bearing is None:
            margin = math.radians(10.0 if rng.random() < 0.85 else 25.0)
            bearing = rng.uniform(-self.hfov / 2 - margin, self.hfov / 2 + margin)
        phi = self.yaw + bearing
        return np.array([self.cam[0] + dist * math.cos(phi), self.cam[1] + dist * math.sin(phi)]), dist, bearing

    def _fits(self, xy, radius: float) -> bool:
        if np.linalg.norm(xy - self.base[:2]) < radius + 0.45 or np.linalg.norm(xy - self.cam[:2]) < radius + 0.12:
            return False
        return all(np.linalg.norm(xy - p) >= radius + r for p, r in self.taken)

    def _colour(self, default, p_default: float):
        rng = self.rng
        return tuple(_jitter_rgba(rng, default, 0.12) if rng.random() < p_default else _random_rgba(rng))

    def human(self):
        rng = self.rng
        xy, dist, _ = self._where()
        h, r = rng.uniform(1.5, 1.9), rng.uniform(0.2, 0.3)
        rgba = self._colour(_HUMAN_RGBA, 0.55)
        yaw, tilt = rng.uniform(-math.pi, math.pi), rng.normal(0.0, 0.04)
        if not self._fits(xy, r):
            return None
        self.taken.append((xy, r))
        return Placed.human(xy, h, r, rgba, yaw, tilt, dist)

    def ball(self):
        rng = self.rng
        xy, dist, _ = self._where()
        r = rng.uniform(0.06, 0.15)
        u = rng.random()
        if u < 0.3:
            z = r  # rolling
        elif u < 0.75:  # in the air, within the vertical field of view
            half_v = self.vfov / 2 + math.radians(4.0)
            z = self.cam[2] + dist * math.tan(rng.uniform(-half_v, half_v))
        else:
            z = rng.uniform(r, 2.4)
        z = max(z, r)
        rgba = self._colour(_BALL_RGBA, 0.5)
        if not self._fits(xy, r) or np.linalg.norm(np.r_[xy, z] - self.cam) < r + 0.15:
            return None
        self.taken.append((xy, r))
        return Placed.ball((xy[0], xy[1], z), r, rgba, dist)

    def stick(self):
        rng = self.rng
        xy, dist, bearing = self._where()
        r, length = rng.uniform(0.015, 0.03), rng.uniform(1.0, 2.0)
        z = rng.uniform(0.08, 0.6) if rng.random() < 0.7 else rng.uniform(0.6, 1.4)
        if rng.random() < 0.3:  # poked at the robot: end-on or nearly
            heading = self.yaw + bearing + math.pi + rng.normal(0.0, 0.25)
        else:
            heading = rng.uniform(-math.pi, math.pi)
        pitch = rng.uniform(-math.radians(25), math.radians(25))
        rgba = self._colour(_STICK_RGBA, 0.55)
        ob = Placed.stick((xy[0], xy[1], z), heading, pitch, length, r, rgba, dist)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, np.asarray(ob.quat))
        tip = np.asarray(ob.pos)
        tail = tip - R.reshape(3, 3)[:, 0] * length
        if tail[2] < r or _segment_distance(self.cam, tip, tail) < 0.3 or _segment_distance(self.base, tip, tail) < 0.5:
            return None
        self.taken.append((0.5 * (tip[:2] + tail[:2]), r + 0.05))
        return ob

    def flight(self) -> list[Placed]:
        """The movers of a ``'flight'`` scene: 1–3 balls (:meth:`flying_ball`), a moving stick
        (40 %), a standing person (30 %)."""
        rng = self.rng
        out = []
        n_ball = int(rng.choice((1, 2, 3), p=[0.5, 0.35, 0.15]))
        want = ["ball"] * n_ball + (["stick"] if rng.random() < 0.4 else []) + (["human"] if rng.random() < 0.3 else [])
        make = {"ball": self.flying_ball, "stick": self.moving_stick, "human": self.human}
        for kind in want:
            for _ in range(8):
                ob = make[kind]()
                if ob is not None:
                    out.append(ob)
                    break
        return out

    def flying_ball(self):
        """A ball at 2–7 m (75 %, else 0.6–2 m) in view, moving at 3–8 m/s: in the air within the
        vertical field of view (85 %; half of those thrown towards the camera, the others in
        any direction) or rolling."""
        rng = self.rng
        dist = rng.uniform(2.0, 7.0) if rng.random() < 0.75 else rng.uniform(0.6, 2.0)
        bearing = rng.uniform(-self.hfov / 2 - math.radians(5.0), self.hfov / 2 + math.radians(5.0))
        xy, dist, _ = self._where(dist=dist, bearing=bearing)
        r = rng.uniform(0.06, 0.15)
        speed = rng.uniform(3.0, 8.0)
        if rng.random() < 0.15:  # rolling
            z = r
            phi = rng.uniform(-math.pi, math.pi)
            direction = np.array([math.cos(phi), math.sin(phi), 0.0])
        else:
            half_v = self.vfov / 2 + math.radians(2.0)
            z = max(self.cam[2] + dist * math.tan(rng.uniform(-half_v, half_v)), r + 0.02)
            if rng.random() < 0.5:  # thrown at the robot
                direction = self.cam + rng.normal(0.0, 0.5, 3) - np.array([xy[0], xy[1], z])
            else:
                direction = rng.normal(size=3)
            direction = direction / max(float(np.linalg.norm(direction)), 1e-9)
        v = speed * direction
        rgba = self._colour(_BALL_RGBA, 0.5)
        centre = np.array([xy[0], xy[1], z])
        reach = 0.5 * EXPOSURE_S[1] * speed
        if not self._fits(xy, r + reach) or np.linalg.norm(centre - self.cam) < r + reach + 0.15:
            return None
        self.taken.append((xy, r + reach))
        return Placed.ball(centre, r, rgba, dist, v)

    def moving_stick(self):
        """A stick as :meth:`stick`, translating at 0.5–3 m/s: along its shaft (a poke, 60 %)
        or in any direction."""
        ob = self.stick()
        if ob is None:
            return None
        rng = self.rng
        speed = rng.uniform(0.5, 3.0)
        if rng.random() < 0.6:
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, np.asarray(ob.quat))
            direction = R.reshape(3, 3)[:, 0] * (1.0 if rng.random() < 0.7 else -1.0)
        else:
            direction = rng.normal(size=3)
            direction /= max(float(np.linalg.norm(direction)), 1e-9)
        return dataclasses.replace(ob, velocity=tuple(float(x) for x in speed * direction))

    def statics(self, at_most: int) -> list[Placed]:
        rng = self.rng
        out = []
        n = min(at_most, int(rng.choice(6, p=[0.25, 0.25, 0.2, 0.15, 0.1, 0.05])))
        for _ in range(n):
            shape = rng.choice(4, p=[0.45, 0.2, 0.2, 0.15])
            if shape == 0:  # crate
                size = rng.uniform(0.15, 1.2, 3)
            elif shape == 1:  # wall
                size = np.array([rng.uniform(1.5, 6.0), rng.uniform(0.08, 0.3), rng.uniform(0.4, 2.5)])
            elif shape == 2:  # pole or post
                w = rng.uniform(0.04, 0.25)
                size = np.array([w, w * rng.uniform(0.7, 1.4), rng.uniform(0.5, 2.5)])
            else:  # slab, bench
                size = np.array([rng.uniform(0.5, 2.5), rng.uniform(0.3, 1.2), rng.uniform(0.05, 0.5)])
            dist = rng.uniform(0.8, 12.0)  # (drawn before the bearing: the order fixes the stream)
            bearing = rng.uniform(-self.hfov / 2 - 0.4, self.hfov / 2 + 0.4)
            xy, _, _ = self._where(dist=dist, bearing=bearing)
            yaw = rng.uniform(-math.pi, math.pi)
            rgba = tuple(_jitter_rgba(rng, _STATIC_RGBA, 0.15) if rng.random() < 0.3 else _random_rgba(rng))
            radius = 0.5 * float(np.hypot(size[0], size[1]))
            if not self._fits(xy, radius):
                continue
            self.taken.append((xy, radius))
            out.append(Placed.box(xy, size, yaw, rgba))
        return out


# -- data sets on disk ------------------------------------------------------------------------


def shard_ranges(images: int, shard_images: int = SHARD_IMAGES) -> list[tuple[int, int]]:
    """The (start, stop) image ranges of the shards of a set of ``images``."""
    return [(a, min(a + shard_images, images)) for a in range(0, images, shard_images)]


def _meta(rig: SensorRig, seed: int, split: int, shard_images: int, variant: str = "") -> dict:
    k = rig.intrinsics
    extra = {"variant": variant, "flight_generator": FLIGHT_VERSION, "exposure_s": list(EXPOSURE_S),
             "blur_step_px": BLUR_STEP_PX} if variant else {}
    return {**extra, "generator": GENERATOR_VERSION, "seed": int(seed), "split": int(split), "classes": list(CLASSES),
            "shard_images": int(shard_images), "big_every": BIG_EVERY, "small_wh": [k.width, k.height],
            "big_wh": list(BIG_WH), "hfov_deg": round(math.degrees(k.hfov_rad), 6),
            "camera_body_xyz_m": [round(float(v), 6) for v in rig.body_from_camera.t],
            "camera_body_R": [round(float(v), 6) for v in rig.body_from_camera.R.reshape(-1)]}


def _shard_path(folder: Path, a: int, b: int) -> Path:
    return folder / f"shard-{a:06d}-{b:06d}.npz"


def _render_shard(renderer: SceneRenderer, folder: Path, split: int, a: int, b: int, big: bool,
                  variant: str = "") -> int:
    images, boxes, classes, owner, pixels, dist = [], [], [], [], [], []
    for i in range(a, b):
        rgb, labels = renderer.sample(i, split, big, variant)
        for c, box, n, dm in labels:
            boxes.append(box)
            classes.append(c)
            owner.append(i - a)
            pixels.append(n)
            dist.append(dm)
        images.append(rgb)
    tmp = folder / f".tmp-{os.getpid()}-{a:06d}.npz"
    np.savez_compressed(tmp, images=np.stack(images), boxes=np.asarray(boxes, np.float32).reshape(-1, 4),
                        classes=np.asarray(classes, np.int64), image=np.asarray(owner, np.int32),
                        pixels=np.asarray(pixels, np.int32), distance_m=np.asarray(dist, np.float32))
    os.replace(tmp, _shard_path(folder, a, b))
    return len(boxes)


def _worker(args) -> tuple[int, int, int]:
    rig, seed, folder, split, jobs, variant = args
    renderer = SceneRenderer(rig, seed)
    done = 0
    try:
        for a, b, big in jobs:
            done += _render_shard(renderer, Path(folder), split, a, b, big, variant)
    finally:
        renderer.close()
    return len(jobs), done, os.getpid()


def render_dataset(folder, images: int, *, rig: SensorRig, seed: int = 0, split: int = 0,
                   shard_images: int = SHARD_IMAGES, workers: int = 1, progress=None, variant: str = "") -> dict:
    """Render (or reuse) images 0 .. ``images``−1 of ``split`` (of the scene ``variant``,
    :data:`VARIANTS`) into ``folder``; what it did.

    Shards already there with the same ``meta.json`` are kept; any other shard file is removed
    when the meta differs (a different seed, split, camera or generator). ``progress(text)`` is
    called with a line now and then; ``workers`` processes render shards in parallel.
    """
    if images < 1:
        raise ValueError(f"need at least 1 image, found {images}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if variant not in VARIANTS:
        raise ValueError(f"unknown scene variant {variant!r} (choose one of {', '.join(map(repr, VARIANTS))})")
    meta = _meta(rig, seed, split, shard_images, variant)
    meta_path = folder / "meta.json"
    old = None
    if meta_path.is_file():
        try:
            old = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            old = None
    if old != meta:
        for f in folder.glob("shard-*.npz"):
            f.unlink()
        meta_path.write_text(json.dumps(meta, indent=1) + "\n")
    ranges = shard_ranges(images, shard_images)
    todo = [(a, b, k % BIG_EVERY == BIG_EVERY - 1) for k, (a, b) in enumerate(ranges)
            if not _shard_path(folder, a, b).is_file()]
    t0 = time.perf_counter()
    say = progress or (lambda text: None)
    if todo:
        say(f"rendering {sum(b - a for a, b, _ in todo)} of {images} {variant + ' ' if variant else ''}images "
            f"(split {split}, seed {seed}) "
            f"into {folder} with {workers} process(es)")
        workers = max(1, min(int(workers), len(todo)))
        if workers == 1:
            _worker((rig, seed, str(folder), split, todo, variant))
        else:
            import multiprocessing as mp

            chunks = [todo[w::workers] for w in range(workers)]
            with mp.get_context("spawn").Pool(workers) as pool:
                for _ in pool.imap_unordered(_worker, [(rig, seed, str(folder), split, c, variant) for c in chunks]):
                    pass
    seconds = time.perf_counter() - t0
    if todo:
        say(f"rendered in {seconds:.0f} s")
    return {"folder": str(folder), "images": images, "rendered": sum(b - a for a, b, _ in todo),
            "reused": images - sum(b - a for a, b, _ in todo), "seconds": round(seconds, 1),
            "shards": [str(_shard_path(folder, a, b)) for a, b in ranges], "meta": meta}
