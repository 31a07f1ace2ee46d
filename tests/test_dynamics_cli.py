"""``--dynamics`` end to end: the command line refuses a bad spec in one line before anything
runs, a campaign's identity holds the spec only when it changes something (every existing
campaign keeps its identity), and a one-trial campaign of the robot perturbed every way runs and
records what it ran with in its row and its trial.json."""

from __future__ import annotations

import json

import pytest

from aprebot.cli.missions import DYNAMICS_HELP
from aprebot.eval.missions.campaign import _mission_config, campaign_identity
from aprebot_sim.world.dynamics import DYNAMICS_KEYS, DynamicsSpecError

ALL = "friction=0.4,payload_kg=3,motor_strength=0.8,action_delay_s=0.04,camera_latency_s=0.14,odom_latency_s=0.045"


def test_the_help_names_every_key():
    for key in DYNAMICS_KEYS:
        assert key in DYNAMICS_HELP


@pytest.mark.parametrize("argv", [["eval", "--suite", "quick", "--trials", "1", "--dynamics", "bogus=1"],
                                  ["run", "--scenario", "front_human", "--no-plot", "--dynamics", "payload_kg=99"]])
def test_cli_bad_dynamics_is_one_line_exit_2(argv, run_cli, tmp_path):
    out_dir = tmp_path / "out"
    rc, out, err = run_cli(*argv, "--out", out_dir)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("--dynamics:"), err
    assert argv[-1].split("=")[0] in lines[0]
    assert "Traceback" not in err and out == ""
    assert not out_dir.exists()  # refused before anything was built


def _identity(cfg, **kw):
    return campaign_identity(suite="quick", base_seed=0, perception="privileged", tree="trees/aprebot.yaml",
                             config=cfg, **kw)


def test_the_campaign_identity_holds_the_spec_only_when_it_changes_something(cfg):
    plain = _identity(cfg)
    assert "dynamics" not in plain
    assert _identity(cfg, dynamics=None) == _identity(cfg, dynamics="") == _identity(cfg, dynamics="payload_kg=0") \
        == plain
    perturbed = _identity(cfg, dynamics=" payload_kg=3.0 ,friction=0.40")
    assert perturbed["dynamics"] == "friction=0.4,payload_kg=3"  # canonical
    assert {k: v for k, v in perturbed.items() if k != "dynamics"} == plain
    with pytest.raises(DynamicsSpecError, match="friction=9"):
        _identity(cfg, dynamics="friction=9")


def test_the_config_section_at_its_defaults_is_not_part_of_the_identity(cfg):
    assert "sim_dynamics" not in _mission_config(cfg)  # as before the section existed
    heavier = cfg.with_sets(["sim_dynamics.payload_kg=3"])
    assert _mission_config(heavier)["sim_dynamics"]["payload_kg"] == 3.0
    assert _identity(heavier)["config_sha256"] != _identity(cfg)["config_sha256"]


@pytest.mark.integration
def test_a_one_trial_campaign_with_every_perturbation_runs_and_records_it(run_cli, tmp_path):
    out = tmp_path / "eval"
    rc, stdout, err = run_cli("eval", "--suite", "quick", "--trials", 1, "--workers", 1, "--perception", "privileged",
                              "--dynamics", ALL, "--out", out, "--json")
    assert rc == 0, err
    assert json.loads(stdout)["trials"] == 1
    assert json.loads((out / "campaign.json").read_text())["dynamics"] == ALL
    row = json.loads((out / "results.jsonl").read_text().splitlines()[0])
    assert row["dynamics"] == ALL and row["dynamics_values"]["action_delay_s"] == 0.04
    assert isinstance(row["fell"], bool)
    trial = json.loads((out / "trials" / "0000" / "trial.json").read_text())
    assert trial["dynamics"] == ALL and trial["dynamics_model"]["action_delay_s"] == 0.04
