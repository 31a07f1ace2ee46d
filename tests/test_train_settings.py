"""The training runs' settings (aprebot.train.settings, config/train.yaml): one declaration, read
from the config; --quick gives way to an overlay or a --set, a command's own option to nothing."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

from aprebot.config import load_config
from aprebot.train import settings as ts

CLASSES = [ts.DetectorTrainSettings, ts.PredictorRunSettings, ts.PredictorTrainSettings, ts.SkillTrainSettings,
           ts.MotionsSettings, ts.ReflexEnvSettings, ts.ReflexTrainSettings, ts.DistillSettings, ts.OmniEnvSettings,
           ts.OmniTrainSettings]


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_the_shipped_config_holds_the_declared_defaults(cls):
    cfg = load_config()
    assert cls.from_config(cfg) == cls() == cls.from_config(None)  # None: a dormant section (no [train] extra)
    assert cls.__name__.endswith("Settings") and cls.SECTION.startswith("train_")
    s = cls()
    assert pickle.loads(pickle.dumps(s)) == s  # the environments' processes receive them
    for f in dataclasses.fields(cls):  # a list key reads back as the tuple the field holds
        assert isinstance(getattr(cls.from_config(cfg), f.name), type(getattr(s, f.name)))


def test_quick_replaces_only_the_shipped_defaults_and_the_options_override_all(tmp_path):
    overlay = tmp_path / "mine.yaml"
    overlay.write_text("train_reflex:\n  n_steps: 32\n", encoding="utf-8")
    cfg = load_config(files=[overlay], sets=["train_reflex.hidden=32"])
    s = ts.ReflexTrainSettings.from_config(cfg, quick=True, seed=3)
    assert (s.seed, s.hidden, s.n_steps, s.batch_size, s.total_steps) == (3, 32, 32, 64, 256)
    assert ts.ReflexTrainSettings.from_config(cfg, quick=True, hidden=8).hidden == 8
    assert ts.ReflexTrainSettings.from_config(load_config(), quick=True) == ts.ReflexTrainSettings.quick()


def test_the_reflex_environment_mirrors_the_trees_settings():
    cfg = load_config(sets=["threat.alpha=0.7", "reflex.trigger_beta=0.4", "prediction.enabled=false",
                            "train_reflex_env.g_floor=0.5"])
    env = ts.ReflexEnvSettings.from_config(cfg, randomise=False)
    assert (env.threat_alpha, env.trigger_beta, env.lookahead_s, env.g_floor, env.randomise) == (0.7, 0.4, 0.0, 0.5,
                                                                                                  False)


def test_the_detectors_declared_input_is_the_networks():
    from aprebot.train.detector.model import IMGSZ_WH

    assert ts.DetectorTrainSettings().imgsz == IMGSZ_WH
