"""The learning-curve plot of a PPO run (:func:`plot_curve`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_curve"]


def plot_curve(curve: list, path: Path, *, title: str, xlabel: str, skills: bool = True) -> None:
    """The learning curve ``curve`` (``progress['curve']`` of :func:`aprebot.train.rl.ppo.ppo_learn`)
    as a PNG at ``path``: dodge, fall (and with ``skills`` skill-use) rates and the episode return
    against the steps; nothing when the curve is empty."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not curve:
        return
    steps = np.array([c["steps"] for c in curve])
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(steps, [c["dodge_rate"] for c in curve], label="dodge rate")
    ax[0].plot(steps, [c["fall_rate"] for c in curve], label="fall rate")
    if skills:
        ax[0].plot(steps, [c["skill_rate"] for c in curve], label="skill used")
    if any("stop_rate" in c for c in curve):
        ax[0].plot(steps, [c.get("stop_rate", np.nan) for c in curve], label="stop rate (not hit)")
    ax[0].set_xlabel(xlabel)
    ax[0].set_ylim(0, 1)
    ax[0].legend()
    ax[1].plot(steps, [c["reward_mean"] for c in curve])
    ax[1].set_xlabel(xlabel)
    ax[1].set_ylabel("episode return")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
