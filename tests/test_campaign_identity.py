"""What a campaign's identity holds: the tree with the files it extends, the config trials read."""

from __future__ import annotations

import shutil
from pathlib import Path

from aprebot.config import load_config
from aprebot.eval.missions.campaign import campaign_identity

REPO = Path(__file__).resolve().parents[1]


def _identity(tree, cfg):
    return campaign_identity(suite="quick", base_seed=0, perception="lidar", tree=str(tree), config=cfg)


def test_an_ablation_s_identity_changes_with_the_tree_it_extends(tmp_path):
    for name in ("aprebot.yaml", "ablation_no_reorient.yaml"):
        shutil.copy(REPO / "trees" / name, tmp_path / name)
    cfg = load_config()
    before = _identity(tmp_path / "ablation_no_reorient.yaml", cfg)["tree_sha256"]
    base = tmp_path / "aprebot.yaml"
    base.write_text(base.read_text().replace("max_rate_rad_s: $reorient.max_yaw_rate_rad_s", "max_rate_rad_s: 1.5"))
    assert _identity(tmp_path / "ablation_no_reorient.yaml", cfg)["tree_sha256"] != before


def test_training_settings_are_not_part_of_a_campaign():
    cfg = load_config()
    assert _identity(REPO / "trees" / "aprebot.yaml", cfg) == _identity(
        REPO / "trees" / "aprebot.yaml", cfg.with_sets(["train_reflex.ent_coef=0.02"]))
    assert _identity(REPO / "trees" / "aprebot.yaml", cfg) != _identity(
        REPO / "trees" / "aprebot.yaml", cfg.with_sets(["threat.alpha=0.3"]))
