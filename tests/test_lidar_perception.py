"""The LiDAR perception mode (``--perception lidar``) on generated point clouds: a robot standing
at the origin, a noisy ground ring and objects sampled on their visible sides, fed through
:class:`LidarPerception` the way the mission loop does (odometry every 20 ms tick, each frame on
the first tick after its scan ends, at the configured ``lidar.rate_hz``: every 5th tick at 10 Hz);
plus the pipeline's pieces (deskew, DBSCAN, voxels, IoU, gate, Kalman) against simple references."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from structlog.testing import capture_logs

from aprebot.config import load_config
from aprebot.perception.lidar.pipeline import LidarPerception
from aprebot.perception.lidar.frontend import (Clusters, PoseBuffer, dbscan, filter_points, register,
                                               voxel_downsample)
from aprebot.core.geometry import box_iou
from aprebot.perception.lidar.tracker import BoxTracker, association_cost
from aprebot.core.frames import LidarFrame, Odometry, rig_from_config
from aprebot.core.transforms import yaw_to_quat

TICK_S = 0.02          # control period of the mission loop
BASE_Z_M = 0.30        # the base stands this high: the ground is z = 0 with the default base_height_m
RANGE_NOISE_M = 0.02   # σ of the point noise (the simulator's MID-360 range noise)


@pytest.fixture(scope="module")
def rig(cfg):
    return rig_from_config(cfg)


def odom_at(t_s: float, yaw_rad: float = 0.0, yaw_rate: float = 0.0) -> Odometry:
    """The robot standing at the origin (yawed by ``yaw_rad``), base at BASE_Z_M."""
    return Odometry(float(t_s), np.array([0.0, 0.0, BASE_Z_M]), yaw_to_quat(yaw_rad), np.zeros(3),
                    np.array([0.0, 0.0, yaw_rate]))


# ------------------------------------------------------------------------ synthetic objects
# Each object gives, for a sensor position and per-point times, points on its side facing the
# sensor (W frame). ``n`` is the number of returns it gives per 20000-point frame.


@dataclass
class Cylinder:
    """An upright cylinder (a person) of radius r, from the ground to height h, its axis at
    ``p0`` + ``v`` t (xy, m and m/s)."""

    p0: tuple
    v: tuple = (0.0, 0.0)
    r: float = 0.25
    h: float = 1.7
    z0: float = 0.0
    n: int = 300

    def center(self, t: float) -> np.ndarray:
        return np.array([self.p0[0] + self.v[0] * t, self.p0[1] + self.v[1] * t, self.z0 + 0.5 * self.h])

    def sample(self, sensor: np.ndarray, times: np.ndarray, rng) -> np.ndarray:
        k = times.size
        c = np.array([self.center(t) for t in times])
        phi = np.arctan2(sensor[1] - c[:, 1], sensor[0] - c[:, 0])  # from the axis to the sensor
        s = rng.uniform(-1.0, 1.0, k)  # across the line of sight, as rays spread evenly in angle
        th = phi + np.arcsin(s)
        z = rng.uniform(self.z0, self.z0 + self.h, k)
        return np.column_stack([c[:, 0] + self.r * np.cos(th), c[:, 1] + self.r * np.sin(th), z])

    def blocks(self, sensor: np.ndarray, points: np.ndarray, times: np.ndarray) -> np.ndarray:
        """(k,) bool: whether this cylinder stands between the sensor and each point."""
        c = np.array([self.center(t) for t in times])
        d = points - sensor
        d_xy2 = np.maximum(np.einsum("ij,ij->i", d[:, :2], d[:, :2]), 1e-12)
        s = np.einsum("ij,ij->i", c[:, :2] - sensor[:2], d[:, :2]) / d_xy2  # nearest approach along the ray
        near = sensor[None, :2] + s[:, None] * d[:, :2]
        miss = np.hypot(near[:, 0] - c[:, 0], near[:, 1] - c[:, 1])
        # the ray enters the cylinder this far (fraction of the ray) before its nearest approach
        back = np.sqrt(np.maximum(self.r ** 2 - miss ** 2, 0.0) / d_xy2)
        s_in = s - back
        z_in = sensor[2] + s_in * d[:, 2]
        return (miss < self.r) & (s_in > 0.0) & (s_in < 1.0) & (z_in > self.z0) & (z_in < self.z0 + self.h)


@dataclass
class Sphere:
    """A ball of radius r whose centre is ``p0`` + ``v`` t (m, m/s)."""

    p0: tuple
    v: tuple = (0.0, 0.0, 0.0)
    r: float = 0.15
    n: int = 120

    def center(self, t: float) -> np.ndarray:
        return np.asarray(self.p0, dtype=float) + np.asarray(self.v, dtype=float) * t

    def sample(self, sensor: np.ndarray, times: np.ndarray, rng) -> np.ndarray:
        k = times.size
        c = np.array([self.center(t) for t in times])
        u = rng.normal(size=(k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        to_sensor = sensor[None, :] - c
        u = np.where((np.einsum("ij,ij->i", u, to_sensor) < 0)[:, None], -u, u)  # the visible half
        return c + self.r * u


@dataclass
class Box:
    """An axis-aligned box, still: centre xy ``c``, sizes ``size`` (m), its bottom ``z0`` m above
    the ground (0: standing on it)."""

    c: tuple
    size: tuple
    n: int = 400
    z0: float = 0.0

    def center(self, t: float) -> np.ndarray:
        return np.array([self.c[0], self.c[1], self.z0 + 0.5 * self.size[2]])

    def sample(self, sensor: np.ndarray, times: np.ndarray, rng) -> np.ndarray:
        lo = np.array([self.c[0] - self.size[0] / 2, self.c[1] - self.size[1] / 2, self.z0])
        hi = np.array([self.c[0] + self.size[0] / 2, self.c[1] + self.size[1] / 2, self.z0 + self.size[2]])
        faces = []  # (axis, value, area) of every face whose outside the sensor is on
        for ax in range(3):
            for val, side in ((lo[ax], -1), (hi[ax], 1)):
                if (sensor[ax] - val) * side > 0:
                    other = [a for a in range(3) if a != ax]
                    faces.append((ax, val, float(np.prod(hi[other] - lo[other]))))
        area = np.array([f[2] for f in faces])
        which = rng.choice(len(faces), size=times.size, p=area / area.sum())
        pts = rng.uniform(lo, hi, size=(times.size, 3))
        for i, (ax, val, _) in enumerate(faces):
            pts[which == i, ax] = val
        return pts


def ground_ring(n: int, rng, r_min: float = 1.0, r_max: float = 8.0) -> np.ndarray:
    """``n`` ground points (z ≈ 0) spread evenly over a ring around the origin."""
    r = np.sqrt(rng.uniform(r_min ** 2, r_max ** 2, n))
    a = rng.uniform(-math.pi, math.pi, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), rng.normal(0.0, 0.01, n)])


@dataclass
class Scene:
    """Objects, ground and optional clutter seen by the LiDAR of a robot at the origin. Object
    and ground return counts (``n``, ``ground_points``) are per 20000-point frame (10 Hz) and
    scale with the configured ``lidar.points_per_frame``; ``noise_points`` are per frame."""

    config: object
    objects: list = field(default_factory=list)
    ground_points: int = 1500
    noise_points: int = 0  # uniform random returns in the region of interest, per frame
    seed: int = 0

    def __post_init__(self):
        self.rng = np.random.default_rng(self.seed)
        self.period_s = 1.0 / self.config.lidar.rate_hz
        self.scale = self.config.lidar.points_per_frame / 20000.0
        self.mount = np.asarray(rig_from_config(self.config).body_from_lidar.t, dtype=float)
        self.sensor_w = np.array([0.0, 0.0, BASE_Z_M]) + self.mount  # the robot is at identity yaw

    def frame(self, t_stamp: float) -> LidarFrame:
        """The frame whose scan starts at ``t_stamp`` (points in L; the robot at rest, yaw 0)."""
        rng = self.rng
        period = self.period_s
        chunks_p, chunks_t = [], []
        for obj in self.objects:
            n = max(1, int(round(obj.n * self.scale)))
            t_off = rng.uniform(0.0, period, n)
            pts = obj.sample(self.sensor_w, t_stamp + t_off, rng)
            hidden = np.zeros(n, dtype=bool)
            for other in self.objects:  # what another object hides from the sensor returns nothing
                if other is not obj and hasattr(other, "blocks"):
                    hidden |= other.blocks(self.sensor_w, pts, t_stamp + t_off)
            chunks_p.append(pts[~hidden])
            chunks_t.append(t_off[~hidden])
        n_ground = int(round(self.ground_points * self.scale))
        chunks_p.append(ground_ring(n_ground, rng))
        chunks_t.append(rng.uniform(0.0, period, n_ground))
        if self.noise_points:
            k = self.noise_points
            r = np.sqrt(rng.uniform(1.0, 7.5 ** 2, k))
            a = rng.uniform(-math.pi, math.pi, k)
            chunks_p.append(np.column_stack([r * np.cos(a), r * np.sin(a), rng.uniform(0.15, 3.0, k)]))
            chunks_t.append(rng.uniform(0.0, period, k))
        p_w = np.concatenate(chunks_p)
        t_off = np.concatenate(chunks_t)
        p_w = p_w + rng.normal(0.0, RANGE_NOISE_M, p_w.shape)
        order = np.argsort(t_off, kind="stable")  # firing order
        p_l = (p_w - self.sensor_w)[order]
        return LidarFrame(float(t_stamp), p_l.astype(np.float32), t_off[order].astype(np.float32),
                          np.full(p_l.shape[0], 100.0, dtype=np.float32))


def run_scene(perception: LidarPerception, scene: Scene, t_end_s: float, *, replace=None):
    """Tick the mission loop from 0 to ``t_end_s``: odometry every tick and, on the first tick
    after a scan ends, its frame (stamped at the scan's start). ``replace(j, t, frame)`` may swap
    frame ``j`` (0, 1, ...) for another (a bad one) or None. Yields (tick time, Perception, whether
    a frame came)."""
    period = scene.period_s
    j = 0  # the next frame to deliver
    for k in range(int(round(t_end_s / TICK_S))):
        t = k * TICK_S
        frame = None
        if t >= (j + 1) * period - 1e-9:
            j = int(math.floor(t / period + 1e-9)) - 1  # the last one that completed (none skipped here)
            frame = scene.frame(j * period)
            if replace is not None:
                frame = replace(j, t, frame)
            j += 1
        yield t, perception.update(t, odom_at(t), frame, None), frame is not None


def frames_in(config, t_end_s: float) -> int:
    """How many frames :func:`run_scene` delivers over ``t_end_s``."""
    period = 1.0 / config.lidar.rate_hz
    last_tick = (int(round(t_end_s / TICK_S)) - 1) * TICK_S
    return int(math.floor(last_tick / period + 1e-9))


def nearest(objects, t: float, p: np.ndarray, dims: int = 2) -> tuple[int, float]:
    """Index of the object whose centre at ``t`` is nearest ``p`` (first ``dims`` axes), and its distance."""
    d = [float(np.linalg.norm(o.center(t)[:dims] - p[:dims])) for o in objects]
    return int(np.argmin(d)), min(d)


def walker(y: float = 3.0, x0: float = -1.5, v: float = 1.0) -> Cylinder:
    """A person-sized cylinder (r 0.25 m, 1.7 m tall) walking along x at ``v`` m/s."""
    return Cylinder(p0=(x0, y), v=(v, 0.0), r=0.25, h=1.7)


# ------------------------------------------------------------------------ moving objects


def test_a_walking_person_gives_one_track_with_its_velocity_position_and_radius(cfg, rig):
    person = walker()
    perception = LidarPerception(cfg, rig)
    seen = []  # (t, id, p, v, r) at every tick from 1 s on
    for t, out, _ in run_scene(perception, Scene(cfg, [person]), 3.0):
        if t >= 1.0 - 1e-9:
            assert len(out.lidar) == 1, f"t={t:.2f}: {len(out.lidar)} tracks reported"
            seen.append((t, int(out.lidar.ids[0]), out.lidar.p[0], out.lidar.v[0], float(out.lidar.r[0])))
    assert len({s[1] for s in seen}) == 1, "the person's track changed id"
    for t, _, p, v, r in seen:
        c = person.center(t)
        assert np.hypot(*(p[:2] - c[:2])) < 0.15, f"t={t:.2f}: position {p} vs true {c}"
        assert abs(p[2] - c[2]) < 0.3
        assert v[0] > 0.5 and abs(v[0] - 1.0) < 0.4 and abs(v[1]) < 0.4, f"t={t:.2f}: velocity {v}"
        assert 0.15 < r < 0.4, f"t={t:.2f}: radius {r}"
    v = np.array([s[3] for s in seen])
    # the velocity averaged over 0.5 s, and over the whole 2 s
    window = int(round(0.5 / TICK_S))
    smooth = np.array([v[i:i + window].mean(axis=0) for i in range(0, len(v) - window + 1)])
    assert np.all(np.abs(smooth[:, 0] - 1.0) < 0.25) and np.all(np.abs(smooth[:, 1]) < 0.25)
    assert abs(v[:, 0].mean() - 1.0) < 0.1 and abs(v[:, 1].mean()) < 0.1
    stats = perception.stats()
    assert stats["tracks_births"] == 1 and stats["tracks_confirmed"] == 1
    assert stats["lidar_frames_used"] == frames_in(cfg, 3.0) and stats["lidar_frames_bad"] == 0


def test_a_person_is_confirmed_within_half_a_second_of_the_first_frame(cfg, rig):
    perception = LidarPerception(cfg, rig)
    first = next(t for t, out, _ in run_scene(perception, Scene(cfg, [walker()]), 2.0) if len(out.lidar))
    assert first <= 1.0 / cfg.lidar.rate_hz + 0.5  # from the first frame: a few hits and the motion test


CROSSINGS = {
    # a ball at head height flies over a low cart: the same xy at the same instant, 0.65 m of air
    # between them (apart only in height: the association's |Δz| term keeps them)
    "different_heights": lambda: [Sphere(p0=(-1.5, 3.0, 1.4), v=(1.0, 0.0, 0.0), r=0.15),
                                  Cylinder(p0=(1.5, 3.0), v=(-1.0, 0.0), r=0.2, h=0.6)],
    # two people pass 0.6 m apart (0.1 m between shoulders): the nearer hides most of the farther
    # for half a second, whose cluster shrinks to the slivers beside the nearer one
    "side_by_side": lambda: [walker(y=3.0, x0=-1.5, v=1.0), walker(y=3.6, x0=1.5, v=-1.0)],
}


def check_ids_kept_through_a_crossing(config, rig, objects, dims: int, seed: int) -> None:
    """The objects cross at x = 0 at t = 1.5 s: the two tracks seen before it (each within 0.25 m
    of one object, nearest in the first ``dims`` axes) are the only ones reported, and after it
    each is still on its own object."""
    perception = LidarPerception(config, rig)
    owner: dict[int, int] = {}  # track id -> object index, from the tracks before the crossing
    reported: set[int] = set()
    after = []
    for t, out, got in run_scene(perception, Scene(config, objects, seed=seed), 3.5):
        reported.update(int(i) for i in out.lidar.ids)
        if not got:
            continue
        rows = {int(i): out.lidar.p[k] for k, i in enumerate(out.lidar.ids)}
        if 0.8 <= t <= 1.1:  # both tracked, well apart
            assert len(rows) == 2, f"t={t:.2f}: {sorted(rows)}"
            for i, p in rows.items():
                obj, d = nearest(objects, t, p, dims)
                assert d < 0.25
                assert owner.setdefault(i, obj) == obj
        if t >= 2.2:  # well past each other
            after.append((t, rows))
    assert sorted(owner.values()) == [0, 1], owner
    assert reported == set(owner), f"tracks other than the two: {sorted(reported - set(owner))}"
    assert after
    for t, rows in after:
        assert set(rows) == set(owner), f"t={t:.2f}: {sorted(rows)} reported, {sorted(owner)} expected"
        for i, p in rows.items():
            obj, d = nearest(objects, t, p, dims)
            assert obj == owner[i], f"t={t:.2f}: ids swapped (track {i} now on object {obj})"
            assert d < 0.25


@pytest.mark.integration
@pytest.mark.parametrize("case", sorted(CROSSINGS))
def test_two_obstacles_crossing_keep_their_ids(cfg, rig, case):
    for seed in (1, 2, 3):  # a few noise draws: an association that swaps now and then fails here
        check_ids_kept_through_a_crossing(cfg, rig, CROSSINGS[case](), 3 if case == "different_heights" else 2,
                                          seed=seed)


# ------------------------------------------------------------------------ what must not be reported

MOTION_FILTER_OFF = ["lidar_tracking.static_map=false", "lidar_tracking.motion_eps_p_m2=0",
                     "lidar_tracking.motion_eps_v_m_s=0"]


def reported_ticks(config, rig, objects, t_end_s: float, **scene) -> tuple[int, LidarPerception]:
    """How many ticks reported any track, over ``t_end_s`` of the scene."""
    perception = LidarPerception(config, rig)
    n = sum(len(out.lidar) > 0 for _, out, _ in run_scene(perception, Scene(config, objects, **scene), t_end_s))
    return n, perception


def cube() -> Box:
    return Box(c=(3.0, 0.0), size=(0.5, 0.5, 0.5), n=100)


#: Boxes standing around the robot: straight ahead (one face seen), and two seen across a corner.
STATIC_BOXES = (lambda: cube(), lambda: Box(c=(2.0, -1.5), size=(0.5, 0.5, 0.5), n=150),
                lambda: Box(c=(-1.6, 1.7), size=(0.6, 0.6, 0.6), n=240))


@pytest.mark.integration
@pytest.mark.parametrize("sets", [[], ["lidar_tracking.static_map=false"]], ids=["default", "motion_filter_alone"])
def test_a_static_box_is_never_reported(rig, sets):
    config = load_config(sets=sets)
    for k, make in enumerate(STATIC_BOXES):
        for seed in range(3):  # a few noise draws: a filter that passes a box now and then fails here
            n, perception = reported_ticks(config, rig, [make()], 4.0, seed=seed)
            assert n == 0, f"box {k} (seed {seed}) was reported on {n} ticks"
            # it was seen, tracked and confirmed: what dropped it is the static test, not a missed detection
            assert perception.stats()["tracks_confirmed"] >= 1


def test_the_static_box_scene_would_catch_a_broken_motion_filter(rig):
    n, _ = reported_ticks(load_config(sets=MOTION_FILTER_OFF), rig, [cube()], 4.0)
    assert n > 150  # reported from its confirmation on: the scene tests the filter, not the detector


@pytest.mark.integration
def test_a_long_wall_is_never_reported(cfg, rig):
    wall = Box(c=(0.0, 3.0), size=(6.0, 0.15, 1.2), n=1500)  # 6 m long, 3 m in front
    n, _ = reported_ticks(cfg, rig, [wall], 5.0)
    assert n == 0, f"the wall was reported on {n} ticks"


@pytest.mark.integration
def test_a_short_wall_panel_is_never_reported(cfg, rig):
    # a 1.5 m panel, shorter than max_cluster_size_m and long and thin enough for the elongation
    # rule (which reports a cluster by its point nearest the sensor: a poked stick's tip)
    panel = Box(c=(0.0, 3.0), size=(1.5, 0.15, 1.2), n=475)
    n, _ = reported_ticks(cfg, rig, [panel], 5.0)
    assert n == 0, f"the panel was reported on {n} ticks"


@pytest.mark.integration
def test_random_clutter_points_are_never_reported(cfg, rig):
    n, perception = reported_ticks(cfg, rig, [], 5.0, noise_points=200)
    assert n == 0, f"noise was reported on {n} ticks"
    assert perception.stats()["lidar_frames_used"] == frames_in(cfg, 5.0)


@pytest.mark.integration
def test_random_clutter_points_leave_the_person_as_the_only_track(cfg, rig):
    person = walker()
    perception = LidarPerception(cfg, rig)
    ids = set()
    for t, out, _ in run_scene(perception, Scene(cfg, [person], noise_points=200), 3.0):
        if t >= 1.0:
            assert len(out.lidar) == 1, f"t={t:.2f}: {len(out.lidar)} tracks"
            # (a stray point joining the person's cluster may shift it a little)
            assert np.hypot(*(out.lidar.p[0, :2] - person.center(t)[:2])) < 0.3  # stray points joining its cluster shift it (up to 0.26 m seen)
            ids.add(int(out.lidar.ids[0]))
    assert len(ids) == 1


# ------------------------------------------------------------------------ a person who stops


@dataclass
class Pauser(Cylinder):
    """A person-sized cylinder walking at ``v`` from ``p0``, standing still from ``t_stop`` to
    ``t_go`` (s), then walking on at the same velocity."""

    t_stop: float = 2.5
    t_go: float = 6.5

    def center(self, t: float) -> np.ndarray:
        walked = min(t, self.t_stop) + max(0.0, t - self.t_go)
        return np.array([self.p0[0] + self.v[0] * walked, self.p0[1] + self.v[1] * walked, self.z0 + 0.5 * self.h])


def pause_scene() -> list:
    """A person walks in along y = 1.5 m, stops 1.6 m from the robot for 4 s and walks on; a box
    stands still 1.4 m from the robot all along."""
    return [Pauser(p0=(-3.0, 1.5), v=(1.0, 0.0), r=0.25, h=1.7, t_stop=2.5, t_go=6.5),
            Box(c=(1.0, -1.0), size=(0.5, 0.5, 0.5), n=150)]


def run_pause(config, rig, t_end_s: float = 9.0):
    objects = pause_scene()
    perception = LidarPerception(config, rig)
    rows = [(t, out) for t, out, _ in run_scene(perception, Scene(config, objects, seed=4), t_end_s)]
    return objects, rows


@pytest.mark.integration
def test_a_person_who_stops_near_the_robot_keeps_one_id_and_is_reported_all_along(cfg, rig):
    objects, rows = run_pause(cfg, rig)
    person = objects[0]
    assert np.hypot(*person.center(4.0)[:2]) < 2.0  # the pause is within 2 m of the robot
    first = next(t for t, out in rows if len(out.lidar))
    assert first < 1.0
    ids = set()
    for t, out in rows:
        if t < first:
            continue
        # only the person, every tick, through the 4 s standing still and after
        assert len(out.lidar) == 1, f"t={t:.2f}: {len(out.lidar)} tracks"
        ids.add(int(out.lidar.ids[0]))
        assert np.hypot(*(out.lidar.p[0, :2] - person.center(t)[:2])) < 0.35, f"t={t:.2f}"
        if 3.5 <= t <= 6.4:  # standing: its velocity settles to rest
            assert np.hypot(*out.lidar.v[0, :2]) < 0.5, f"t={t:.2f}: {out.lidar.v[0]}"
    assert len(ids) == 1, f"the person changed id: {sorted(ids)}"
    # and walking again it is reported moving on
    t, out = rows[-1]
    assert out.lidar.v[0, 0] > 0.5


@pytest.mark.integration
def test_the_pause_scene_would_catch_a_tracker_that_drops_a_still_person(rig):
    """Without the keep (the behaviour before it) the person is lost while standing and comes back
    under a new id: the scene tests the keep, not luck."""
    _, rows = run_pause(load_config(sets=["lidar_tracking.keep_still_radius_m=0"]), rig)
    standing = [len(out.lidar) for t, out in rows if 4.5 <= t <= 6.4]
    assert sum(n == 0 for n in standing) > len(standing) // 2
    assert len({int(i) for _, out in rows for i in out.lidar.ids}) >= 2


@pytest.mark.integration
def test_a_person_who_stops_far_from_the_robot_is_let_go(cfg, rig):
    """The keep is for what stands near the robot: a person who stops 5 m away is dropped (as
    static as a box once it stands) and is reported again only when it walks on."""
    person = Pauser(p0=(-3.0, 5.0), v=(1.0, 0.0), r=0.25, h=1.7, t_stop=2.5, t_go=7.5)
    perception = LidarPerception(cfg, rig)
    seen = {round(t, 2): len(out.lidar) for t, out, _ in run_scene(perception, Scene(cfg, [person], seed=2), 8.5)}
    assert seen[2.0] == 1 and seen[7.0] == 0


def test_a_track_that_never_moved_far_is_not_kept(cfg):
    """Clutter that flickered into a track (confirmed and dynamic, but it never went anywhere) is no
    person who walked in: the keep needs keep_still_min_travel_m of travel from where it was born."""
    tracker = box_tracker(cfg)
    rng = np.random.default_rng(3)
    for k in range(12):  # jitters in place by ±0.1 m
        tracker.step(clusters([[1.0 + rng.uniform(-0.1, 0.1), 1.0, 0.9]], t_s=0.05 * k), robot_xy_m=[0.0, 0.0])
    tracker.confirmed[:], tracker.dynamic[:] = True, True
    assert not tracker.kept_still().any()
    walked = box_tracker(cfg)
    for k in range(12):  # walks 1.1 m toward the robot at 2 m/s
        walked.step(clusters([[3.0 - 0.1 * k, 1.0, 0.9]], t_s=0.05 * k), robot_xy_m=[0.0, 0.0])
    assert walked.confirmed.all() and walked.dynamic.all() and walked.kept_still().all()
    far = box_tracker(cfg)
    for k in range(12):
        far.step(clusters([[5.0 - 0.1 * k, 3.0, 0.9]], t_s=0.05 * k), robot_xy_m=[0.0, 0.0])
    assert far.dynamic.all() and not far.kept_still().any()  # 4.6 m away: beyond keep_still_radius_m


# ------------------------------------------------------------------------ slow movers
# Over motion_window_s (0.5 s) a person at 0.15-0.3 m/s moves no more than a box's centroid
# jitters: the slow test (displacement over slow_window_s) must find them, and the static map
# must not absorb the cells under them (a 0.5 m wide body stays over a 0.2 m cell for seconds).


@dataclass
class Stroller(Cylinder):
    """A person-sized cylinder standing at ``p0`` until ``t_start`` (s), then walking at ``v`` (m/s)."""

    t_start: float = 0.0

    def center(self, t: float) -> np.ndarray:
        w = max(0.0, t - self.t_start)
        return np.array([self.p0[0] + self.v[0] * w, self.p0[1] + self.v[1] * w, self.z0 + 0.5 * self.h])


def person_coverage(config, rig, objects, t_end_s: float, seed: int = 0):
    """Per tick: (t, whether a reported track lies within MATCH_SLOW_M (xy) of ``objects[0]``, the
    number of other reported tracks, the person's track ids)."""
    perception = LidarPerception(config, rig)
    rows = []
    for t, out, _ in run_scene(perception, Scene(config, objects, seed=seed), t_end_s):
        c = objects[0].center(t)[:2]
        d = np.hypot(out.lidar.p[:, 0] - c[0], out.lidar.p[:, 1] - c[1]) if len(out.lidar) else np.zeros(0)
        on = d <= MATCH_SLOW_M
        rows.append((t, bool(on.any()), int((~on).sum()), set(out.lidar.ids[on].tolist()), out.lidar.v[on]))
    return rows


MATCH_SLOW_M = 0.5  # a track this close (xy) to the person's centre is the person's (eval-perception's match)


@pytest.mark.integration
@pytest.mark.parametrize("speed", [0.15, 0.3])
def test_a_slow_walker_from_behind_is_tracked_within_1_5_s_of_coming_within_4_m_and_never_dropped(cfg, rig, speed):
    """A person standing 4.6 m behind the robot (its cells age meanwhile) walks straight at it from
    t = 1 s: reported within 1.5 s of coming within 4 m, and from then on at every tick, under one
    id, at about its speed, with no other track."""
    person = Stroller(p0=(-4.6, 0.15), v=(speed, 0.0), t_start=1.0)
    t_near = 1.0 + 0.6 / speed  # within 4 m from here
    rows = person_coverage(cfg, rig, [person], t_near + 3.0)
    first = next((t for t, on, *_ in rows if on), math.inf)
    assert first <= t_near + 1.5, f"first tracked at {first:.2f} s, within 4 m at {t_near:.2f} s"
    after = [r for r in rows if r[0] >= first]
    dropped = [round(t, 2) for t, on, *_ in after if not on]
    assert not dropped, f"dropped while moving at {dropped[:5]} ({len(dropped)} ticks)"
    assert all(other == 0 for _, _, other, *_ in rows), "a track other than the person's"
    assert len(set().union(*(ids for *_, ids, _ in after))) == 1, "the person changed id"
    v = np.concatenate([vel for t, *_, vel in after if t >= first + 1.0])
    assert abs(np.mean(v[:, 0]) - speed) < 0.1 and abs(np.mean(v[:, 1])) < 0.1, np.mean(v, axis=0)


@pytest.mark.integration
def test_a_slow_walker_crossing_beside_the_robot_is_never_dropped(cfg, rig):
    """The hardest case for the static map: a person at 0.15 m/s walking across the line of sight
    2.5 m from the robot, whose seen side slides along itself (a cell stays under it for ~4 s):
    tracked within 2 s and never dropped after."""
    person = Stroller(p0=(-0.6, 2.5), v=(0.15, 0.0))
    rows = person_coverage(cfg, rig, [person], 8.0, seed=1)
    first = next((t for t, on, *_ in rows if on), math.inf)
    assert first <= 2.0, f"first tracked at {first:.2f} s"
    dropped = [round(t, 2) for t, on, *_ in rows if t >= first and not on]
    assert not dropped, f"dropped at {dropped[:5]} ({len(dropped)} ticks)"
    assert all(other == 0 for _, _, other, *_ in rows)


@pytest.mark.integration
def test_the_slow_walker_scene_would_catch_a_tracker_without_the_slow_test(rig):
    """With the slow test off (its displacement out of reach) the 0.15 m/s walker is not reported
    for most of the time: the scene tests the slow test, not the 0.5 s one."""
    config = load_config(sets=["lidar_tracking.slow_min_displacement_m=100"])
    person = Stroller(p0=(-4.6, 0.15), v=(0.15, 0.0), t_start=1.0)
    rows = person_coverage(config, rig, [person], 8.0)
    assert sum(on for _, on, *_ in rows) < 0.5 * len(rows)


@pytest.mark.integration
def test_a_box_partly_hidden_by_a_passer_by_is_never_reported(cfg, rig):
    """A person walking past between the robot and a box hides a part of it that slides across it
    (the box's centroid shifts with the shadow): the person is reported, the box never."""
    box = Box(c=(3.5, 0.3), size=(0.8, 0.8, 0.8), n=400)
    person = Stroller(p0=(2.0, -2.5), v=(0.0, 0.6), t_start=0.5)
    perception = LidarPerception(cfg, rig)
    for t, out, _ in run_scene(perception, Scene(cfg, [box, person], seed=5), 9.0):
        for p in out.lidar.p:
            assert np.hypot(*(p[:2] - box.center(t)[:2])) > 0.6, f"t={t:.2f}: the box was reported at {p}"


# ------------------------------------------------------------------------ the static map, exported


@pytest.mark.integration
def test_the_static_map_exports_low_background_near_the_robot(cfg, rig):
    near = Box(c=(1.5, 0.0), size=(0.4, 0.4, 0.5), n=200)
    far = Box(c=(-5.0, 0.0), size=(0.6, 0.6, 0.6), n=200)       # beyond static_export_radius_m
    shelf = Box(c=(0.0, -1.8), size=(0.6, 0.4, 0.2), n=150, z0=1.0)  # above static_export_max_height_m
    person = walker(y=2.0)                                         # walks past: never background
    lt = cfg.lidar_tracking
    assert np.hypot(*far.c) > lt.static_export_radius_m and shelf.z0 > lt.static_export_max_height_m
    perception = LidarPerception(cfg, rig)
    out_at = {}
    for t, out, _ in run_scene(perception, Scene(cfg, [near, far, shelf, person], seed=1), 4.0):
        out_at[round(t, 2)] = out
    assert len(out_at[1.0].static_xy) == 0  # nothing has stood long enough yet
    cells = out_at[3.98].static_xy
    assert cells.ndim == 2 and cells.shape[1] == 2 and len(cells)
    half = 0.2 + lt.static_cell_m  # the box's half width and one cell (cells straddle its faces)
    on_near = (np.abs(cells[:, 0] - near.c[0]) <= half) & (np.abs(cells[:, 1] - near.c[1]) <= half)
    assert on_near.all(), f"cells off the near box: {cells[~on_near].tolist()}"
    assert on_near.sum() >= 2
    assert np.all(np.hypot(cells[:, 0], cells[:, 1]) <= lt.static_export_radius_m)
    assert len(np.unique(cells, axis=0)) == len(cells)  # each column once


@pytest.mark.integration
def test_the_static_map_export_follows_its_radius_and_height(rig):
    near = Box(c=(1.5, 0.0), size=(0.4, 0.4, 0.5), n=200)
    shelf = Box(c=(0.0, -1.8), size=(0.6, 0.4, 0.2), n=150, z0=1.0)
    config = load_config(sets=["lidar_tracking.static_export_radius_m=1.0", "lidar_tracking.static_export_max_height_m=1.5"])
    perception = LidarPerception(config, rig)
    out = None
    for _, out, _ in run_scene(perception, Scene(config, [near, shelf], seed=1), 4.0):
        pass
    cells = out.static_xy  # the near box is now out of radius, the shelf (1.8 m) too
    assert len(cells) == 0
    config = load_config(sets=["lidar_tracking.static_export_max_height_m=1.5"])
    perception = LidarPerception(config, rig)
    for _, out, _ in run_scene(perception, Scene(config, [near, shelf], seed=1), 4.0):
        pass
    cells = out.static_xy  # now the shelf counts
    assert np.any(np.hypot(cells[:, 0] - shelf.c[0], cells[:, 1] - shelf.c[1]) < 0.5)
    assert np.any(np.hypot(cells[:, 0] - near.c[0], cells[:, 1] - near.c[1]) < 0.5)


# ------------------------------------------------------------------------ fast movers


def test_a_fast_ball_is_reported_within_a_tenth_of_a_second_of_its_first_frame(cfg, rig):
    """A ball flying at 6 m/s 1.2 m up: three detections on one path, off the ground and quick,
    confirm it and make it dynamic (the person's way — four hits, then the motion test over
    four more — takes 0.3 s)."""
    def first_report(cfg) -> tuple[float, float]:
        ball = Sphere(p0=(-4.0, 3.0, 1.2), v=(6.0, -1.0, 0.0), r=0.12, n=80)
        perception = LidarPerception(cfg, rig)
        for t, out, _ in run_scene(perception, Scene(cfg, [ball], seed=5), 1.2):
            if len(out.lidar):
                return t, float(np.linalg.norm(out.lidar.v[0] - np.asarray(ball.v)))
        return math.inf, math.inf

    period = 1.0 / cfg.lidar.rate_hz
    first_frame = period  # the first frame comes on the first tick after its scan
    t, err = first_report(cfg)
    assert t <= first_frame + 2 * period + 0.03, t
    assert err < 2.0  # its velocity is already about right
    slow, _ = first_report(load_config(sets=["lidar_tracking.fast_speed_m_s=100"]))
    assert slow > t + 0.1  # without the fast rule it waits for the motion test


def test_the_ballistic_height_follows_a_bounce(cfg):
    """A ball dropping from 1.5 m with 4 m/s forward, bouncing with restitution 0.6, seen at 20 Hz
    (noise-free centres): the reported vertical velocity follows it through the bounce."""
    e, g, r = cfg.lidar_tracking.bounce_restitution, 9.81, 0.12

    def truth(t: float) -> tuple[float, float]:
        t_hit = math.sqrt(2 * (1.5 - r) / g)
        if t < t_hit:
            return 1.5 - 0.5 * g * t * t, -g * t
        vo = e * g * t_hit
        s = t - t_hit
        return r + vo * s - 0.5 * g * s * s, vo - g * s

    tracker = box_tracker(cfg)
    errs = []
    for k in range(14):
        t = 0.05 * k
        z, vz = truth(t)
        c = np.array([[4.0 * t, 3.0, z]])
        half = np.array([[r, r, r]])
        det = Clusters(c, np.array([r]), c - half, c + half, np.array([t]), np.array([20]),
                       airborne=np.array([z - r > 0.15]), grounded=np.array([z - r <= 0.15]), compact=np.array([True]))
        tracker.step(det, floor_z_m=0.0)
        if k >= 4:
            errs.append(abs(float(tracker.x_v[0][2]) - vz))
    assert len(tracker) == 1
    assert max(errs) < 1.5, np.round(errs, 2)


# ------------------------------------------------------------------------ bad frames


def _nan(frame: LidarFrame, j: int, period: float, config) -> LidarFrame:
    return LidarFrame(frame.t_s, np.full_like(frame.points, np.nan), frame.t_offset_s, frame.intensity)


def _empty(frame: LidarFrame, j: int, period: float, config) -> LidarFrame:
    return LidarFrame.empty(frame.t_s)


def _truncated(frame: LidarFrame, j: int, period: float, config) -> LidarFrame:
    n = len(frame) // 2  # the driver cut the timestamp array short
    return LidarFrame(frame.t_s, frame.points, frame.t_offset_s[:n], frame.intensity[:n])


def _stale(frame: LidarFrame, j: int, period: float, config) -> LidarFrame:
    return LidarFrame(frame.t_s - config.lidar_tracking.max_frame_age_s - 0.1, frame.points, frame.t_offset_s,
                      frame.intensity)


def _out_of_order(frame: LidarFrame, j: int, period: float, config) -> LidarFrame:
    # stamped before the last frame used (fresh enough to pass the age test)
    return LidarFrame((j - 1) * period - 0.01, frame.points, frame.t_offset_s, frame.intensity)


def _bad_stamp(frame: LidarFrame, j: int, period: float, config) -> LidarFrame:
    return LidarFrame(float("nan"), frame.points, frame.t_offset_s, frame.intensity)


BAD_FRAMES = {"all_nan": (_nan, "non-finite"), "empty": (_empty, "empty"), "truncated": (_truncated, "truncated"),
              "stale": (_stale, "stale"), "out_of_order": (_out_of_order, "out-of-order"),
              "nan_stamp": (_bad_stamp, "non-finite frame stamp")}


def run_with_bad_frames(config, rig, bad: dict, t_end_s: float = 2.5):
    """A person walking; frames ``j`` in ``bad`` ({j: make(frame, j, period, config)}) are replaced.
    Returns the perception, the person, and per tick (t, Perception, frame index or None, the
    person's track misses)."""
    person = walker()
    scene = Scene(config, [person])
    perception = LidarPerception(config, rig)
    delivered: list = []

    def replace(j, t, frame):
        delivered.append(j)
        return bad[j](frame, j, scene.period_s, config) if j in bad else frame

    rows = []
    for t, out, got in run_scene(perception, scene, t_end_s, replace=replace):
        rows.append((t, out, delivered[-1] if got else None))
    return perception, person, scene, rows


@pytest.mark.parametrize("kind", sorted(BAD_FRAMES))
def test_a_bad_frame_is_survived_counted_logged_and_the_track_coasts(cfg, rig, kind):
    make, reason = BAD_FRAMES[kind]
    period = 1.0 / cfg.lidar.rate_hz
    j_bad = int(round(1.5 / period))  # a frame once the person is tracked
    with capture_logs() as logs:
        perception, person, scene, rows = run_with_bad_frames(cfg, rig, {j_bad: make})
    k_bad = next(k for k, r in enumerate(rows) if r[2] == j_bad)
    k_next = next(k for k, r in enumerate(rows) if r[2] == j_bad + 1)
    before = rows[k_bad - 1][1].lidar
    assert len(before) == 1
    track_id = int(before.ids[0])
    # coasting: reported on the bad frame's tick and until the next frame, at its prediction
    for t, out, _ in rows[k_bad:k_next]:
        assert out.lidar.ids.tolist() == [track_id], f"t={t:.2f}: {out.lidar.ids.tolist()}"
        assert np.hypot(*(out.lidar.p[0, :2] - person.center(t)[:2])) < 0.25
    # and it lives on under the same id once good frames resume
    for t, out, _ in rows[k_next:]:
        assert out.lidar.ids.tolist() == [track_id], f"t={t:.2f}: {out.lidar.ids.tolist()}"
        assert np.hypot(*(out.lidar.p[0, :2] - person.center(t)[:2])) < 0.15
    stats = perception.stats()
    n_frames = sum(r[2] is not None for r in rows)
    assert stats["lidar_frames_bad"] == 1 and stats["lidar_frames_used"] == n_frames - 1
    if kind == "all_nan":
        assert stats["lidar_points_nonfinite"] > 0
    skipped = [e for e in logs if e["event"] == "lidar_frame_skipped"]
    if kind == "empty":  # normal in the open at 20 Hz (a part of the sweep saw only sky): no warning
        assert all(e["log_level"] != "warning" for e in skipped), skipped
    else:
        assert len(skipped) == 1 and reason in skipped[0]["reason"], skipped
        assert skipped[0]["log_level"] == "warning"


def test_the_tracker_misses_once_per_bad_frame_and_is_updated_on_the_next_good_one(cfg, rig):
    period = 1.0 / cfg.lidar.rate_hz
    j_bad = int(round(1.5 / period))
    bad = {j_bad: _empty, j_bad + 1: _nan}
    scene = Scene(cfg, [walker()])
    perception = LidarPerception(cfg, rig)
    misses = {}  # frame index -> misses of the confirmed tracks right after it
    delivered = []

    def replace(j, t, frame):
        delivered.append(j)
        return bad[j](frame, j, period, cfg) if j in bad else frame

    for _, _, got in run_scene(perception, scene, 2.0, replace=replace):
        if got:
            tracker = perception.pipeline.tracker
            misses[delivered[-1]] = tracker.misses[tracker.confirmed].tolist()
    assert misses[j_bad - 1] == [0]
    assert misses[j_bad] == [1] and misses[j_bad + 1] == [2]  # one miss per bad frame, in a row
    assert misses[j_bad + 2] == [0]  # the next good frame updates it


def test_partly_non_finite_points_are_dropped_and_the_frame_is_used(cfg, rig):
    def some_nan(frame, j, period, cfg):
        pts = frame.points.copy()
        pts[::3] = np.nan  # a third of the returns
        pts[1::7, 2] = np.inf
        return LidarFrame(frame.t_s, pts, frame.t_offset_s, frame.intensity)

    j_bad = int(round(1.5 * cfg.lidar.rate_hz))
    perception, person, _, rows = run_with_bad_frames(cfg, rig, {j_bad: some_nan}, 2.0)
    stats = perception.stats()
    assert stats["lidar_frames_bad"] == 0 and stats["lidar_points_nonfinite"] > 0
    assert perception.pipeline.tracker.misses.min() == 0
    ids = {tuple(out.lidar.ids.tolist()) for t, out, _ in rows if t >= 1.0}
    assert len(ids) == 1 and len(next(iter(ids))) == 1


@pytest.mark.integration
def test_a_run_of_bad_frames_up_to_the_coast_limit_is_survived_and_beyond_it_the_track_dies(cfg, rig):
    period = 1.0 / cfg.lidar.rate_hz
    j0 = int(round(1.5 / period))
    # out of order right after a frame that moved the last stamp on (the truncated one)
    kinds = [BAD_FRAMES[k][0] for k in ("all_nan", "empty", "truncated", "out_of_order", "stale", "nan_stamp")]
    limit = LidarPerception(cfg, rig).pipeline.tracker.frames.max_coast_frames
    assert limit >= 1

    def ids_after(n_bad: int) -> tuple[set, set, dict]:
        bad = {j0 + i: kinds[i % len(kinds)] for i in range(n_bad)}
        perception, _, _, rows = run_with_bad_frames(cfg, rig, bad, 1.5 + n_bad * period + 1.0)
        k_first = next(k for k, r in enumerate(rows) if r[2] == j0)
        before = {int(i) for t, out, _ in rows[:k_first] if t >= 1.0 for i in out.lidar.ids}
        after = {int(i) for t, out, _ in rows[-10:] for i in out.lidar.ids}
        return before, after, perception.stats()

    before, after, stats = ids_after(limit)
    assert len(before) == 1 and after == before  # coasted through, same id
    assert stats["lidar_frames_bad"] == limit
    before, after, stats = ids_after(limit + 1)
    assert len(before) == 1 and len(after) == 1 and after != before  # died; a new id (never reused) after
    assert stats["tracks_deaths"] >= 1


# ------------------------------------------------------------------------ deskew


def test_deskew_sharpens_a_static_pole_and_wall_seen_while_turning(rig):
    """The robot yaws at 2 rad/s (0.2 rad over a 100 ms frame); a pole 3 m ahead sweeps 0.6 m
    in the LiDAR frame. With the pose at each point's time it comes out where it stands."""
    rate, t_stamp, frame_s = 2.0, 1.0, 0.1
    poses = PoseBuffer(1.0)
    for k in range(int(round(1.3 / TICK_S))):  # odometry every tick, up to past the frame's end
        t = k * TICK_S
        poses.add(odom_at(t, yaw_rad=rate * t, yaw_rate=rate))
    rng = np.random.default_rng(3)
    n = 3000
    t_off = rng.uniform(0.0, frame_s, n)  # each point's time in the frame, pole and wall alike
    base = np.array([0.0, 0.0, BASE_Z_M])
    sensor = base + rig.body_from_lidar.t  # the mount sits on the yaw axis
    # the pole: r 0.05 m at (3, 1) from the ground to 1.5 m; the wall: the plane x = 4, |y| < 1.5
    pole = Cylinder(p0=(3.0, 1.0), r=0.05, h=1.5, n=n // 2)
    pole_w = pole.sample(sensor, np.zeros(n // 2), rng)
    wall_w = np.column_stack([np.full(n - n // 2, 4.0), rng.uniform(-1.5, 1.5, n - n // 2),
                              rng.uniform(0.0, 1.5, n - n // 2)])
    world = np.concatenate([pole_w, wall_w])
    # each point measured in L at its own time: p_L = R_BL^T (R(yaw)^T (p_W - base) - t_BL)
    yaw = rate * (t_stamp + t_off)
    c, s = np.cos(yaw), np.sin(yaw)
    d = world - base
    body = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    points_l = (body - rig.body_from_lidar.t) @ rig.body_from_lidar.R
    order = np.argsort(t_off, kind="stable")  # the frame lists them in firing order
    inverse = np.argsort(order)

    def spreads(deskew: bool) -> tuple[float, float, float]:
        w = register(points_l[order].astype(np.float32), t_off[order].astype(np.float32), t_stamp, poses,
                     rig.body_from_lidar, deskew=deskew)[inverse]
        p, q = w[: n // 2], w[n // 2:]
        pole_rms = float(np.sqrt(np.mean(np.sum((p[:, :2] - pole_w[:, :2]) ** 2, axis=1))))
        axis_spread = float(np.sqrt(np.sum(np.var(p[:, :2], axis=0))))  # horizontal spread of the pole
        wall_thickness = float(np.std(q[:, 0]))  # how far the wall's points scatter off its plane
        return pole_rms, axis_spread, wall_thickness

    rms_on, spread_on, wall_on = spreads(True)
    rms_off, spread_off, wall_off = spreads(False)
    assert rms_on < 0.01 and wall_on < 0.01  # up to the 2 ms bins and the pose interpolation
    assert spread_on < 0.05  # the pole is its own 0.1 m width
    assert rms_off > 0.25 and spread_off > 0.12 and wall_off > 0.05  # smeared over the 0.2 rad turn
    assert spread_on < 0.3 * spread_off and wall_on < 0.2 * wall_off


def test_pose_buffer_interpolates_between_and_clamps_outside(rig):
    poses = PoseBuffer(1.0)
    for t, yaw, x in ((0.0, 0.0, 0.0), (0.1, 0.2, 1.0)):
        poses.add(Odometry(t, np.array([x, 0.0, BASE_Z_M]), yaw_to_quat(yaw), np.zeros(3), np.zeros(3)))
    poses.add(Odometry(0.05, np.zeros(3), yaw_to_quat(1.0), np.zeros(3), np.zeros(3)))  # out of order: ignored
    R, p = poses.at(np.array([0.05, -1.0, 5.0]))
    assert p[0] == pytest.approx([0.5, 0.0, BASE_Z_M])
    assert math.atan2(R[0][1, 0], R[0][0, 0]) == pytest.approx(0.1, abs=1e-3)
    assert p[1] == pytest.approx([0.0, 0.0, BASE_Z_M]) and p[2] == pytest.approx([1.0, 0.0, BASE_Z_M])


# ------------------------------------------------------------------------ pieces


def dbscan_reference(points: np.ndarray, eps: float, min_samples: int) -> tuple[np.ndarray, np.ndarray, list]:
    """Textbook O(n²) DBSCAN: labels (−1 noise), the core mask, and each point's neighbours
    (within ``eps``, itself included, as ``min_samples`` counts it)."""
    n = len(points)
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    nbrs = [np.flatnonzero(d[i] <= eps) for i in range(n)]
    core = np.array([len(nb) >= min_samples for nb in nbrs])
    labels = np.full(n, -1)
    cluster = 0
    for i in range(n):
        if not core[i] or labels[i] != -1:
            continue
        labels[i] = cluster
        queue = [i]
        while queue:
            a = queue.pop()
            for b in nbrs[a]:
                if labels[b] == -1:
                    labels[b] = cluster
                    if core[b]:
                        queue.append(b)
        cluster += 1
    return labels, core, nbrs


@pytest.mark.parametrize("min_samples", [1, 2, 3, 5])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dbscan_gives_the_partition_of_a_brute_force_dbscan(seed, min_samples):
    rng = np.random.default_rng(seed)
    blobs = [rng.normal(c, 0.12, size=(40, 3)) for c in ((0, 0, 1), (1.0, 0.2, 1), (3, 3, 0.5))]
    cloud = np.concatenate(blobs + [rng.uniform(-1, 4, size=(60, 3))])
    eps = 0.3
    got = dbscan(cloud, eps, min_samples)
    ref, core, nbrs = dbscan_reference(cloud, eps, min_samples)
    assert got.shape == (len(cloud),)
    assert np.array_equal(got == -1, ref == -1), "different noise points"
    # core points: the same clusters up to renaming (a bijection between the labels)
    pairs = {(int(a), int(b)) for a, b in zip(got[core], ref[core])}
    assert len({a for a, _ in pairs}) == len(pairs) == len({b for _, b in pairs}), pairs
    assert len(set(got[got >= 0])) == len(set(ref[ref >= 0]))
    # border points: in the cluster of one of their core neighbours
    for i in np.flatnonzero(~core & (got >= 0)):
        assert got[i] in {got[j] for j in nbrs[i] if core[j]}
    assert len(set(ref[ref >= 0])) >= (3 if min_samples >= 3 else 1)  # the blobs are found at all


def test_dbscan_of_nothing_and_of_isolated_points():
    assert dbscan(np.zeros((0, 3)), 0.3, 3).shape == (0,)
    far = np.array([[0.0, 0, 0], [5.0, 0, 0], [0, 5.0, 0]])
    assert dbscan(far, 0.3, 2).tolist() == [-1, -1, -1]
    assert sorted(dbscan(far, 0.3, 1).tolist()) == [0, 1, 2]  # each point its own core


def test_voxel_downsample_keeps_one_centroid_and_mean_time_per_voxel():
    rng = np.random.default_rng(5)
    voxel = 0.1
    pts = rng.uniform(-0.35, 0.35, size=(500, 3))  # negative coordinates too
    times = rng.uniform(0.0, 0.1, 500)
    out, t = voxel_downsample(pts, times, voxel)
    keys = [tuple(k) for k in np.floor(pts / voxel).astype(int)]
    groups: dict = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    assert len(out) == len(t) == len(groups)
    expected = {k: (pts[idx].mean(axis=0), times[idx].mean()) for k, idx in groups.items()}
    for p, tt in zip(out, t):
        k = tuple(np.floor(p / voxel).astype(int))  # a centroid lies in its own voxel
        assert p == pytest.approx(expected[k][0]) and tt == pytest.approx(expected[k][1])
    one, t1 = voxel_downsample(np.array([[0.01, 0.01, 0.01], [0.05, 0.07, 0.09]]), np.array([0.0, 1.0]), 0.1)
    assert one.shape == (1, 3) and one[0].tolist() == pytest.approx([0.03, 0.04, 0.05]) and t1.tolist() == [0.5]
    empty, te = voxel_downsample(np.zeros((0, 3)), np.zeros(0), voxel)
    assert empty.shape == (0, 3) and te.shape == (0,)


@pytest.mark.parametrize("yaw", [0.0, 0.6, -2.4])
def test_a_self_box_larger_than_a_metre_removes_every_point_inside_it(yaw, cfg):
    """The self box is the configured one, however large: points inside it but more than 1 m from
    the body horizontally are the robot's too (a ±1 m pre-filter used to keep them), and points
    just outside it stay; with the body yawed as well."""
    config = load_config(sets=["lidar_tracking.self_box_min_m=[-1.6, -1.3, -0.45]",
                               "lidar_tracking.self_box_max_m=[1.8, 1.3, 0.2]"])
    lt = config.lidar_tracking
    assert lt.self_box_min_m == (-1.6, -1.3, -0.45) and lt.self_box_max_m == (1.8, 1.3, 0.2)
    odom = odom_at(0.0, yaw)
    wfb = odom.world_from_body
    inside_b = np.array([[1.7, 0.0, 0.0], [-1.5, 1.2, 0.1], [1.2, -1.25, -0.1], [0.5, 0.5, 0.0]])
    outside_b = np.array([[1.9, 0.0, 0.0], [0.0, 1.4, 0.0], [-1.7, -1.2, 0.0], [2.5, 2.0, 0.0]])
    pts_w = wfb.apply(np.r_[inside_b, outside_b])
    far = np.maximum(np.abs(pts_w[:, 0] - odom.p[0]), np.abs(pts_w[:, 1] - odom.p[1])) > 1.0
    assert far[:3].all()  # beyond what the old ±1 m pre-filter looked at
    keep = filter_points(pts_w, np.asarray(odom.p, dtype=float), wfb, 0.0, lt)
    assert keep.tolist() == [False] * 4 + [True] * 4
    # the default box (0.40 m ahead of the body origin) removes a point inside it, keeps one just ahead of it
    default = cfg.lidar_tracking
    keep = filter_points(wfb.apply(np.array([[0.3, 0.1, 0.0], [0.5, 0.0, 0.0]])), np.asarray(odom.p, dtype=float),
                         wfb, 0.0, default)
    assert keep.tolist() == [False, True]


def test_box_iou_identical_disjoint_touching_and_half_overlapping():
    a_min, a_max = np.array([[0.0, 0, 0]]), np.array([[1.0, 1, 1]])
    b_min = np.array([[0.0, 0, 0], [2.0, 2, 2], [1.0, 0, 0], [0.5, 0, 0]])
    b_max = b_min + 1.0
    iou = box_iou(a_min, a_max, b_min, b_max)
    assert iou.shape == (1, 4)
    assert iou[0].tolist() == pytest.approx([1.0, 0.0, 0.0, 1.0 / 3.0])  # half overlap: 0.5 / 1.5
    assert box_iou(b_min, b_max, a_min, a_max)[:, 0].tolist() == pytest.approx(iou[0].tolist())  # symmetric


def box_tracker(cfg) -> BoxTracker:
    """A tracker with the settings of ``cfg`` (its ``lidar_tracking`` at ``lidar.rate_hz``)."""
    return BoxTracker(cfg.lidar_tracking, cfg.lidar.rate_hz, cfg.inputs.max_track_speed_m_s)


def clusters(centers, radius=0.25, half_h=0.8, t_s=0.0) -> Clusters:
    c = np.atleast_2d(np.asarray(centers, dtype=float))
    k = len(c)
    r = np.full(k, float(radius))
    half = np.column_stack([r, r, np.full(k, half_h)])
    return Clusters(c, r, c - half, c + half, np.full(k, float(t_s)), np.full(k, 50, dtype=np.int64))


def test_association_cost_is_the_paper_cost_and_forbids_pairs_beyond_the_gate():
    pred = np.array([[0.0, 0.0, 1.0]])
    half = np.array([[0.25, 0.25, 0.8]])
    det = clusters([[0.3, 0.4, 1.2], [0.0, 0.99, 1.0], [1.01, 0.0, 1.0], [0.0, 0.0, 1.0]])
    cost = association_cost(pred, pred - half, pred + half, det, gate_m=1.0)
    iou = box_iou(pred - half, pred + half, det.box_min, det.box_max)[0]
    assert cost[0, 0] == pytest.approx(2 * 0.5 + 0.2 - iou[0])
    assert cost[0, 1] == pytest.approx(2 * 0.99 - iou[1])
    assert cost[0, 2] >= 1e6  # beyond the gate: forbidden
    assert cost[0, 3] == pytest.approx(-1.0)  # the same box: −IoU only


def test_a_detection_beyond_the_gate_starts_a_new_track_instead_of_moving_the_old_one(cfg):
    tracker = box_tracker(cfg)
    for k in range(5):
        tracker.step(clusters([[0.0, 3.0, 0.9]], t_s=0.1 * k))
    assert len(tracker) == 1 and tracker.confirmed.all()
    first = int(tracker.ids[0])
    tracker.step(clusters([[cfg.lidar_tracking.gate_m + 0.2, 3.0, 0.9]], t_s=0.5))
    assert len(tracker) == 2
    old = tracker.ids.tolist().index(first)
    assert tracker.misses[old] == 1 and tracker.x_p[old][:2] == pytest.approx([0.0, 3.0], abs=0.05)


def steady_state_velocity_var(q: float, r: float, dt: float) -> tuple[float, float]:
    """A 1-D constant-velocity Kalman filter (white-noise acceleration of spectral density ``q``,
    position noise variance ``r``, one update every ``dt``) once it settles: the velocity variance
    its covariance claims, and the actual variance of its velocity error on a target that moves
    at exactly constant velocity (no acceleration: less than claimed, as the gain expects some)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
    P = np.diag([r, 9.0])
    for _ in range(2000):
        P = F @ P @ F.T + Q
        K = P[:, 0] / (P[0, 0] + r)
        P = P - np.outer(K, P[0, :])
    A = (np.eye(2) - np.outer(K, [1.0, 0.0])) @ F  # error propagation with that gain and Q = 0
    E = np.zeros((2, 2))
    for _ in range(2000):
        E = A @ E @ A.T + np.outer(K, K) * r
    return float(P[1, 1]), float(E[1, 1])


def test_kalman_converges_to_the_true_velocity_of_a_noisy_constant_velocity_target(cfg):
    v_true = np.array([1.2, -0.6, 0.0])
    rng = np.random.default_rng(7)
    rate, sigma = 10.0, 0.05  # detections at 10 Hz, 5 cm of noise on every centre (the configured σ)
    n_frames = 60

    def run(config) -> tuple[np.ndarray, BoxTracker]:
        tracker = box_tracker(config)
        est = []
        for k in range(n_frames):
            t = k / rate
            z = np.array([-2.0, 3.0, 0.9]) + v_true * t + rng.normal(0.0, sigma, 3)
            tracker.step(clusters([z], t_s=t))
            assert len(tracker) == 1
            est.append(tracker.x_v[0].copy())
        return np.array(est), tracker

    params = cfg.lidar_tracking
    est, tracker = run(cfg)
    assert tracker.confirmed[0] and tracker.dynamic[0]
    late = est[20:]
    assert np.abs(late.mean(axis=0) - v_true).max() < 0.1  # unbiased once settled
    # its covariance and its spread are those of the textbook filter (the batched per-axis
    # bookkeeping is right; a manoeuvre reopening the velocity may only raise the variance)
    claimed, actual = steady_state_velocity_var(params.accel_noise_xy_m_s2 ** 2, params.meas_noise_xy_m ** 2,
                                                1.0 / rate)
    assert tracker.P[0, 0, 2] == pytest.approx(claimed, rel=0.05) or tracker.P[0, 0, 2] > claimed
    spread = late[:, :2].std(axis=0)
    assert np.all(spread > 0.6 * math.sqrt(actual)) and np.all(spread < 1.5 * math.sqrt(actual)), \
        (spread, math.sqrt(actual))
    # with little process noise it settles tightly on the true velocity
    quiet = cfg.with_sets(["lidar_tracking.accel_noise_xy_m_s2=0.2", "lidar_tracking.accel_noise_z_m_s2=0.2"])
    est, tracker = run(quiet)
    claimed, _ = steady_state_velocity_var(0.2 ** 2, quiet.lidar_tracking.meas_noise_xy_m ** 2, 1.0 / rate)
    assert tracker.P[0, 0, 2] == pytest.approx(claimed, rel=0.05)
    assert np.abs(est[-1] - v_true).max() < 0.1
    assert np.abs(est[40:].mean(axis=0) - v_true).max() < 0.05
