"""What ``aprebot paper`` runs: the rows of Tables I and II with the paper's figures, the paired
comparisons, the sensor faults, the dynamics perturbations and the targets each is read against.

Pure data (no simulator, no numpy): the CLI's parser and the renderers read it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperFigures", "PaperRow", "ROWS", "ROW", "TABLE1", "TABLE2", "PAIRED", "METHOD_ORDER", "FAULTS",
           "FAULT_METHODS", "FAULT_GOAL_TRIALS", "DYNAMICS", "DYNAMICS_METHODS", "DYNAMICS_NONE",
           "DYNAMICS_GOAL_TRIALS", "DYNAMICS_GOAL_FALLS", "FEASIBILITY_DELAY_S", "OMNI_STOPS_GOAL",
           "WALL_TARGET_S", "FAULTS_PSEUDO_ROW", "DYNAMICS_PSEUDO_ROW", "row_names", "slug"]


@dataclass(frozen=True)
class PaperFigures:
    """One row of the paper's tables, as printed there: (mean, ± value) pairs; ASR in %."""

    asr_pct: tuple[float, float]
    d_min_m: tuple[float, float]
    tnl: tuple[float, float]
    energy_j: tuple[float, float]

    def to_json(self) -> dict:
        return {"asr": list(self.asr_pct), "d_min_m": list(self.d_min_m), "tnl": list(self.tnl),
                "energy_j": list(self.energy_j)}


_APREBOT = PaperFigures((78.7, 8.1), (0.186, 0.035), (0.30, 0.08), (640.0, 140.0))

#: The dodgeability oracle's delay (s after the threat's onset) of the "won / dodgeable" column.
FEASIBILITY_DELAY_S = 0.1


@dataclass(frozen=True)
class PaperRow:
    """One row of our tables: ``method`` (:mod:`aprebot.methods`) over ``perception`` (None: the
    method's own input or default), config overlays ``config`` (file names under ``config/``,
    applied after the user's ``--config``) and ``tree`` (under ``trees/``). ``paper`` holds the
    paper's figures for it and ``paper_row`` which row of which table they come from (None: the
    paper has no such row). ``extra``: shown, but not a competitor (the oracle). ``folder``: the
    campaign folder under OUT (default the name; rows sharing one share the campaign).
    ``feasibility``: the dodgeability oracle's delays (s) this row's campaign runs with (None:
    off; it costs ~6 s of CPU per trial, so only the full system's campaign runs it)."""

    name: str
    label: str
    table: int
    method: str
    perception: str | None = None
    config: tuple[str, ...] = ()
    tree: str = "aprebot.yaml"
    paper: PaperFigures | None = None
    paper_row: str | None = None
    extra: bool = False
    folder: str | None = None
    feasibility: tuple[float, ...] | None = None

    @property
    def campaign(self) -> str:
        return self.folder or self.name


#: Every row, Table I then Table II, in the order they run and print.
ROWS: tuple[PaperRow, ...] = (
    PaperRow("raycast", "Raycast", 1, "raycast",
             paper=PaperFigures((34.8, 10.2), (0.095, 0.030), (0.09, 0.05), (1250.0, 220.0)),
             paper_row="Table I: Raycast"),
    PaperRow("fapp", "FAPP", 1, "fapp",
             paper=PaperFigures((52.1, 9.8), (0.140, 0.030), (0.15, 0.07), (890.0, 180.0)),
             paper_row="Table I: FAPP"),
    PaperRow("omni", "Omni", 1, "omni",
             paper=PaperFigures((66.9, 8.9), (0.135, 0.032), (0.22, 0.06), (930.0, 150.0)),
             paper_row="Table I: Omni"),
    PaperRow("aprebot_paper", "APREBot (paper's design)", 1, "aprebot", "lidar+camera", ("aprebot_paper.yaml",),
             paper=_APREBOT, paper_row="Table I: APREBot (ours)"),
    PaperRow("aprebot", "APREBot (ours)", 1, "aprebot", "lidar+camera", paper=_APREBOT,
             paper_row="Table I: APREBot (ours)", feasibility=(FEASIBILITY_DELAY_S,)),
    PaperRow("privileged", "APREBot, privileged states (oracle upper bound)", 1, "aprebot", "privileged",
             extra=True),
    PaperRow("no_prediction", "w/o Prediction", 2, "aprebot", "lidar+camera", ("ablations/no_prediction.yaml",),
             paper=PaperFigures((74.5, 9.0), (0.168, 0.045), (0.23, 0.09), (700.0, 150.0)),
             paper_row="Table II: w/o Prediction"),
    PaperRow("no_reorient", "w/o Reorient.", 2, "aprebot", "lidar+camera", tree="ablation_no_reorient.yaml",
             paper=PaperFigures((69.8, 9.6), (0.148, 0.044), (0.25, 0.08), (780.0, 160.0)),
             paper_row="Table II: w/o Reorient."),
    PaperRow("no_threat", "w/o Threat", 2, "aprebot", "lidar+camera", tree="ablation_no_threat.yaml",
             paper=PaperFigures((72.9, 9.1), (0.160, 0.050), (0.22, 0.10), (770.0, 170.0)),
             paper_row="Table II: w/o Threat"),
    PaperRow("full", "APREBot (full)", 2, "aprebot", "lidar+camera", paper=_APREBOT,
             paper_row="Table II: APREBot (ours)", folder="aprebot", feasibility=(FEASIBILITY_DELAY_S,)),
)
ROW: dict[str, PaperRow] = {r.name: r for r in ROWS}
TABLE1 = tuple(r.name for r in ROWS if r.table == 1)
TABLE2 = tuple(r.name for r in ROWS if r.table == 2)

#: The paired comparisons (first, second): APREBot against each baseline, the full system
#: against each ablation.
PAIRED: tuple[tuple[str, str], ...] = (("aprebot", "raycast"), ("aprebot", "fapp"), ("aprebot", "omni"),
                                       ("full", "no_prediction"), ("full", "no_reorient"), ("full", "no_threat"))
#: The ordering the paper reports on ASR (Table I), best first.
METHOD_ORDER = ("aprebot", "omni", "fapp", "raycast")
#: Omni's target: it ends recovered (stops) in at least this share of its contact-free trials.
OMNI_STOPS_GOAL = 0.90


def slug(spec: str) -> str:
    """A perturbation's folder name: its spec text without ``=`` (``latency_s=0.1`` ->
    ``latency_s0.1``); ``all`` stays ``all``."""
    return spec.replace("=", "").replace(",", "+")


#: The fault table: (slug, spec text) per fault alone, then all of them at once.
_SINGLE_FAULTS = ("lidar_drop=0.2", "camera_drop=0.2", "latency_s=0.1", "noise_scale=2", "odom_drift_m_s=0.02",
                  "camera_blackout_s=2")
FAULTS: tuple[tuple[str, str], ...] = tuple((slug(t), t) for t in _SINGLE_FAULTS) + (
    ("all", ",".join(_SINGLE_FAULTS)),)
#: The rows whose method is put under the faults.
FAULT_METHODS = ("aprebot", "fapp")
#: APREBot's goal under each fault: it loses at most this many trials net, paired with the
#: no-fault reference on the same trials.
FAULT_GOAL_TRIALS = 3

#: The dynamics section: (JSON key, spec text of ``run_campaign(dynamics=...)``) per perturbation
#: of the simulated robot alone, then all at once; the key is the spec as it reads ("all" for the
#: combination).
_SINGLE_DYNAMICS = ("friction=0.4", "friction=1.2", "payload_kg=3", "motor_strength=0.8", "motor_strength=1.1",
                    "action_delay_s=0.02", "action_delay_s=0.04", "camera_latency_s=0.14", "odom_latency_s=0.045")
DYNAMICS: tuple[tuple[str, str], ...] = tuple((t, t) for t in _SINGLE_DYNAMICS) + (
    ("all", "friction=0.4,payload_kg=3,motor_strength=0.8,action_delay_s=0.04,camera_latency_s=0.14,"
            "odom_latency_s=0.045"),)
#: The key of the unperturbed reference: the Table I campaign's first trials.
DYNAMICS_NONE = "none"
#: The methods put under the dynamics perturbations.
DYNAMICS_METHODS = ("aprebot", "fapp")
#: APREBot's goal under each perturbation: at most this many trials lost net against "none" on
#: the same trials, and at most this many falls.
DYNAMICS_GOAL_TRIALS = 3
DYNAMICS_GOAL_FALLS = 1

#: The wall-time target of the whole command (both tables, faults, dynamics) on 2 cores, s.
WALL_TARGET_S = 75 * 60.0

FAULTS_PSEUDO_ROW = "faults"
DYNAMICS_PSEUDO_ROW = "dynamics"


def row_names() -> tuple[str, ...]:
    """What ``--only`` accepts: every row, ``faults`` (the fault table) and ``dynamics`` (the
    dynamics section)."""
    return tuple(r.name for r in ROWS) + (FAULTS_PSEUDO_ROW, DYNAMICS_PSEUDO_ROW)
