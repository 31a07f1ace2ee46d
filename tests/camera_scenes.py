"""Analytic depth images for the camera-pathway tests: a floor, a far wall and spheres, upright
cylinders and horizontal sticks, seen by a camera 0.35 m above the floor looking along +x of W."""

from __future__ import annotations

import math

import numpy as np

from aprebot.core.frames import CameraIntrinsics

from aprebot.core.transforms import Transform

INTR = CameraIntrinsics.from_hfov(424, 240, math.radians(69.0))
CAM_H = 0.35  # camera height above the floor (m)
#: world ← optical frame of a camera at (0, 0, CAM_H) looking along +x of W
WORLD_FROM_CAM = Transform.mount(0.0, 0.0, CAM_H, optical=True)


def rays():
    v, u = np.mgrid[0:INTR.height, 0:INTR.width]
    d = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, dtype=float)], axis=-1)
    return d @ WORLD_FROM_CAM.R.T  # world directions with unit optical z


def scene(objects, wall_x=9.0):
    """Planar depth (H, W) float32 of a floor at z = 0, a wall at x = ``wall_x`` and ``objects``:
    ('sphere', centre, r), ('cylinder', (x, y), r, height), ('stick', start, end, r)."""
    d = rays()
    o = WORLD_FROM_CAM.t
    t = np.full(d.shape[:2], np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        tw = np.where(d[..., 0] > 0, (wall_x - o[0]) / d[..., 0], np.inf)
    t = np.minimum(t, np.minimum(tf, tw))
    for ob in objects:
        if ob[0] == "sphere":
            t = np.minimum(t, _sphere_t(d, o, np.asarray(ob[1], float), ob[2]))
        elif ob[0] == "cylinder":
            (cx, cy), r, h = ob[1], ob[2], ob[3]
            ox, oy = o[0] - cx, o[1] - cy
            a = d[..., 0] ** 2 + d[..., 1] ** 2
            b = 2 * (d[..., 0] * ox + d[..., 1] * oy)
            disc = b * b - 4 * a * (ox * ox + oy * oy - r * r)
            with np.errstate(invalid="ignore"):
                ts = (-b - np.sqrt(disc)) / (2 * a)
                z = o[2] + ts * d[..., 2]
            t = np.where((disc > 0) & (ts > 0) & (ts < t) & (z >= 0) & (z <= h), ts, t)
        elif ob[0] == "stick":  # sampled as spheres along the shaft
            a0, a1, r = np.asarray(ob[1], float), np.asarray(ob[2], float), ob[3]
            for s in np.linspace(0, 1, 60):
                t = np.minimum(t, _sphere_t(d, o, a0 + s * (a1 - a0), r))
    depth = t  # optical z of a direction with unit optical z is the ray parameter itself
    depth[~np.isfinite(depth)] = 0.0
    return depth.astype(np.float32)


def _sphere_t(d, o, c, r):
    """Ray parameter of the first hit of rays ``d`` from ``o`` on the sphere (c, r); inf: a miss."""
    oc = o - c
    a = (d * d).sum(-1)
    b = 2 * (d @ oc)
    disc = b * b - 4 * a * (oc @ oc - r * r)
    with np.errstate(invalid="ignore"):
        ts = (-b - np.sqrt(disc)) / (2 * a)
    return np.where((disc > 0) & (ts > 0), ts, np.inf)


def box_of(world_points):
    uv = INTR.project(WORLD_FROM_CAM.inverse().apply(np.asarray(world_points, float)))
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])


def sphere_box(c, r):
    c = np.asarray(c, float)
    pts = [c + r * np.array(e) for e in ((0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))]
    return box_of(pts)
