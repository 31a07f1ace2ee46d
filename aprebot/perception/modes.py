"""The perception modes by name (``--perception``): ``lidar`` (Alg. 1), ``lidar+camera`` (Alg. 1 + 2)
and the ``privileged`` oracle. Importing this module registers them all. :func:`build_perception`
wraps the mode in the short-horizon predictor (:class:`~aprebot.perception.predict.source.PredictingSource`)
when ``prediction.enabled``."""

from __future__ import annotations

from aprebot.core.frames import SensorRig
from aprebot.perception import privileged  # noqa: F401  (registers its mode)
from aprebot.perception.base import MODES, PerceptionModeError, PerceptionSource
from aprebot.perception.camera import pipeline as _camera  # noqa: F401  (registers its mode)
from aprebot.perception.lidar import pipeline as _lidar  # noqa: F401  (registers its mode)
from aprebot.perception.predict.source import PredictingSource, load_predictor

__all__ = ["available_modes", "check_mode", "build_perception", "PerceptionModeError"]


def available_modes() -> dict[str, str]:
    """{mode name: description} of every perception mode."""
    return {name: desc for name, (_, desc, _) in MODES.items()}


def check_mode(mode: str) -> None:
    """Raise :class:`PerceptionModeError`, listing the modes, unless ``mode`` is one."""
    modes = available_modes()
    if mode not in modes:
        raise PerceptionModeError(f"unknown perception mode {mode!r}; available: {', '.join(sorted(modes))}")


def build_perception(mode: str, config, rig: SensorRig, oracle=None, predict: bool | None = None) -> PerceptionSource:
    """The source named ``mode``. ``oracle`` is the backend's ground-truth track callable
    (simulator only): it reaches only a mode registered as an oracle, which refuses to start
    without it; every other mode is built with None, so ground truth cannot leak into it.
    ``predict`` (default: the config's ``prediction.enabled``) wraps the source in a
    :class:`PredictingSource`: the tree then sees every track predicted forward by the latency."""
    check_mode(mode)
    factory, _, is_oracle = MODES[mode]
    source = factory(config, rig, oracle if is_oracle else None)
    if predict is None:
        predict = bool(config.prediction.enabled)
    if not predict:
        return source
    pc = config.prediction
    return PredictingSource(source, load_predictor(pc.model, pc.threads), config)
