"""The predictor's input and output encoding, shared by the runtime and the training wing.

Each track is predicted in its own *local frame*: origin at its newest position ``p_ref`` (W),
x axis along the horizontal bearing from the robot to ``p_ref``, z up (W). In that frame an
obstacle coming at the robot moves along −x whatever its direction, so one model serves every
approach. Per step the model reads (:func:`step_features`, :data:`N_FEATURES` values):

- the position relative to ``p_ref`` (3, local, /:data:`POS_SCALE_M`),
- the velocity (3, local, /:data:`VEL_SCALE_M_S`),
- the height above the ground (1, /:data:`Z_SCALE_M`) and the horizontal range from the robot (1, /:data:`RANGE_SCALE_M`),
- ``valid`` (0 on the padding before a short history), ``predicted`` (1 on the model's own outputs fed back),
- the class one-hot over :data:`CLASSES` (``unknown`` when no label is known).

It outputs the next step's displacement (3, local, /:data:`OUT_DP_SCALE_M`) and velocity (3, local,
/:data:`VEL_SCALE_M_S`), :data:`STEP_S` later. The functions take numpy arrays; the training wing
mirrors :func:`step_features` in torch (tests check both agree).
"""

from __future__ import annotations

import numpy as np

__all__ = ["STEP_S", "CLASSES", "N_FEATURES", "N_OUTPUTS", "POS_SCALE_M", "VEL_SCALE_M_S", "Z_SCALE_M",
           "RANGE_SCALE_M", "OUT_DP_SCALE_M", "FEATURES_VERSION", "LocalFrame", "class_onehot", "step_features"]

#: The model's step, s: the LiDAR frame period at 20 Hz.
STEP_S = 0.05
#: Class one-hot order; a track whose label is none of the first three is 'unknown'.
CLASSES = ("human", "ball", "stick", "unknown")
POS_SCALE_M = 1.0
VEL_SCALE_M_S = 5.0
Z_SCALE_M = 1.0
RANGE_SCALE_M = 5.0
OUT_DP_SCALE_M = 0.25  # one step at 5 m/s
N_FEATURES = 3 + 3 + 1 + 1 + 1 + 1 + len(CLASSES)
N_OUTPUTS = 6
#: Version of this encoding, written into the model's metadata and checked at load.
FEATURES_VERSION = 1


def class_onehot(labels) -> np.ndarray:
    """(n, 4) float32 one-hot of class names ('' or anything unlisted: 'unknown')."""
    out = np.zeros((len(labels), len(CLASSES)), dtype=np.float32)
    for i, lb in enumerate(labels):
        k = CLASSES.index(lb) if lb in CLASSES[:-1] else len(CLASSES) - 1
        out[i, k] = 1.0
    return out


class LocalFrame:
    """The local frames of a batch of tracks: ``p_ref`` (n, 3) m W, the robot's position ``robot_xy``
    (n, 2) m W and the ground height ``ground_z`` (n,) m W."""

    def __init__(self, p_ref: np.ndarray, robot_xy: np.ndarray, ground_z: np.ndarray):
        self.p_ref = np.asarray(p_ref, dtype=np.float64).reshape(-1, 3)
        n = self.p_ref.shape[0]
        robot_xy = np.broadcast_to(np.asarray(robot_xy, dtype=np.float64), (n, 2))
        d = self.p_ref[:, :2] - robot_xy
        rng = np.hypot(d[:, 0], d[:, 1])
        far = rng > 1e-6
        self.cos = np.where(far, d[:, 0] / np.where(far, rng, 1.0), 1.0)
        self.sin = np.where(far, d[:, 1] / np.where(far, rng, 1.0), 0.0)
        self.range_m = rng  # horizontal distance robot -> p_ref
        self.z_ref = self.p_ref[:, 2] - np.broadcast_to(np.asarray(ground_z, dtype=np.float64), (n,))

    def _rot(self, x: np.ndarray, sign: float) -> np.ndarray:
        c = self.cos.reshape((-1,) + (1,) * (x.ndim - 2))
        s = sign * self.sin.reshape((-1,) + (1,) * (x.ndim - 2))
        out = np.empty_like(x, dtype=np.float64)
        out[..., 0] = c * x[..., 0] + s * x[..., 1]
        out[..., 1] = -s * x[..., 0] + c * x[..., 1]
        out[..., 2] = x[..., 2]
        return out

    def position_to_local(self, p_world: np.ndarray) -> np.ndarray:
        """(n, ..., 3) W positions → local (relative to ``p_ref``, rotated)."""
        shape = (-1,) + (1,) * (p_world.ndim - 2) + (3,)
        return self._rot(p_world - self.p_ref.reshape(shape), +1.0)

    def vector_to_local(self, v_world: np.ndarray) -> np.ndarray:
        return self._rot(v_world, +1.0)

    def position_to_world(self, p_local: np.ndarray) -> np.ndarray:
        shape = (-1,) + (1,) * (p_local.ndim - 2) + (3,)
        return self._rot(p_local, -1.0) + self.p_ref.reshape(shape)

    def vector_to_world(self, v_local: np.ndarray) -> np.ndarray:
        return self._rot(v_local, -1.0)


def step_features(p_local: np.ndarray, v_local: np.ndarray, z_ref: np.ndarray, range_ref: np.ndarray,
                  valid: np.ndarray, predicted: np.ndarray, onehot: np.ndarray) -> np.ndarray:
    """(n, ..., N_FEATURES) float32 inputs from local positions/velocities (n, ..., 3), the local
    frames' ``z_ref`` and ``range_ref`` (n,), flags (n, ...) and the one-hot (n, 4)."""
    extra = (1,) * (p_local.ndim - 2)
    zr = z_ref.reshape((-1,) + extra)
    rr = range_ref.reshape((-1,) + extra)
    z = (p_local[..., 2] + zr) / Z_SCALE_M
    rng = np.hypot(p_local[..., 0] + rr, p_local[..., 1]) / RANGE_SCALE_M
    oh = np.broadcast_to(onehot.reshape((onehot.shape[0],) + extra + (len(CLASSES),)),
                         p_local.shape[:-1] + (len(CLASSES),))
    valid = np.asarray(valid, dtype=np.float64)
    feats = np.concatenate([p_local / POS_SCALE_M * valid[..., None], v_local / VEL_SCALE_M_S * valid[..., None],
                            (z * valid)[..., None], (rng * valid)[..., None], valid[..., None],
                            np.broadcast_to(np.asarray(predicted, dtype=np.float64), valid.shape)[..., None], oh],
                           axis=-1)
    return feats.astype(np.float32)
