"""The one-step LSTM in torch, its rollout with its own outputs fed back (as the runtime does it),
and the torch mirror of :func:`aprebot.perception.predict.features.step_features`."""

from __future__ import annotations

import torch
from torch import nn

from aprebot.perception.predict.features import (CLASSES, N_FEATURES, N_OUTPUTS, OUT_DP_SCALE_M, POS_SCALE_M,
                                                 RANGE_SCALE_M, VEL_SCALE_M_S, Z_SCALE_M)

__all__ = ["OneStepLSTM", "step_features_torch", "rollout_torch"]


class OneStepLSTM(nn.Module):
    """x (n, N_FEATURES), h, c (n, hidden) -> y (n, 6), h', c': one LSTM cell and an MLP head."""

    def __init__(self, hidden: int = 64, head: int = 64):
        super().__init__()
        self.hidden = int(hidden)
        self.cell = nn.LSTMCell(N_FEATURES, hidden)
        self.head = nn.Sequential(nn.Linear(hidden, head), nn.Tanh(), nn.Linear(head, N_OUTPUTS))

    def forward(self, x, h, c):
        h, c = self.cell(x, (h, c))
        return self.head(h), h, c


def step_features_torch(p_local, v_local, z_ref, range_ref, valid, predicted, onehot):
    """Torch version of ``step_features`` for (n, 3) inputs (one step)."""
    z = (p_local[:, 2] + z_ref) / Z_SCALE_M
    rng = torch.sqrt((p_local[:, 0] + range_ref) ** 2 + p_local[:, 1] ** 2 + 1e-12) / RANGE_SCALE_M
    vd = valid[:, None]
    return torch.cat([p_local / POS_SCALE_M * vd, v_local / VEL_SCALE_M_S * vd, (z * valid)[:, None],
                      (rng * valid)[:, None], vd, predicted[:, None], onehot], dim=1)


def rollout_torch(model: OneStepLSTM, x_hist, p_last_local, z_ref, range_ref, onehot, steps: int,
                  max_step_m: float = 1.0):
    """Outputs over the history (n, H, 6) and the rolled-out local positions and velocities
    (n, steps, 3) — step k's input is the model's own prediction, as at runtime."""
    n, H, _ = x_hist.shape
    h = x_hist.new_zeros(n, model.hidden)
    c = x_hist.new_zeros(n, model.hidden)
    ys = []
    for j in range(H):
        y, h, c = model(x_hist[:, j], h, c)
        ys.append(y)
    ones = x_hist.new_ones(n)
    p = p_last_local
    ps, vs = [], []
    for k in range(steps):
        dp = y[:, :3] * OUT_DP_SCALE_M
        norm = dp.norm(dim=1, keepdim=True).clamp_min(1e-9)
        dp = torch.where(norm > max_step_m, dp * (max_step_m / norm), dp)
        p = p + dp
        v = y[:, 3:] * VEL_SCALE_M_S
        ps.append(p)
        vs.append(v)
        if k + 1 < steps:
            y, h, c = model(step_features_torch(p, v, z_ref, range_ref, ones, ones, onehot), h, c)
    return torch.stack(ys, 1), torch.stack(ps, 1), torch.stack(vs, 1)


assert len(CLASSES) == 4
