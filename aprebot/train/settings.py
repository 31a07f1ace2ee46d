"""Config sections of the training runs (``config/train.yaml``): the hyper-parameters of every
``aprebot train <what>`` command, one section each, and the classes their settings are read into.

Each section is declared once here as :class:`~aprebot.config.params.Param` s; its settings
class (``DetectorTrainSettings``, ``ReflexTrainSettings``, …) is a frozen dataclass generated from
the same declaration: its fields are the section's keys (their declared defaults the field
defaults) and a few *run fields* the command line sets (the seed, the process counts, a starting
model), which are no config keys. ``Settings.from_config(cfg)`` reads the section of a loaded
config; ``--quick`` replaces the values that still come from ``config/train.yaml`` (an overlay's
or a ``--set``'s value wins over it), and the command's own options (``--epochs``, ``--steps``, …)
override both. A run's checkpoint compares an identity made of these fields, and its model card
records them (``dataclasses.asdict``).

Registered through the ``aprebot.config`` entry point; ``EXTRA`` names the extra it needs: without
the ``[train]`` extra the sections are dormant (accepted in an overlay, not loaded) and the
settings classes read their declared defaults.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Sequence

from aprebot.config.params import Param
from aprebot.config.schema import float_param, int_param, register_section

__all__ = ["TRAIN_DEFAULTS", "EXTRA", "DetectorTrainSettings", "PredictorRunSettings", "PredictorTrainSettings",
           "SkillTrainSettings", "MotionsSettings", "ReflexEnvSettings", "ReflexTrainSettings", "DistillSettings",
           "OmniEnvSettings", "OmniTrainSettings", "finetune_value"]

TRAIN_DEFAULTS = "train.yaml"

#: The extra that makes these sections active (aprebot.config.schema.discover).
EXTRA = "train"


def _bool(name, default, description) -> Param:
    return Param(name, bool, default, "-", description)


def _str(name, default, description, choices=None) -> Param:
    return Param(name, str, default, "-", description, choices=choices)


def _floats(name, default, unit, description, length=None) -> Param:
    return Param(name, list, tuple(default), unit, description, item_type=float, length=length)


def _ints(name, default, unit, description, length=None) -> Param:
    return Param(name, list, tuple(default), unit, description, item_type=int, length=length)


_SECTIONS: dict[str, dict[str, Param]] = {}


def _section(name: str, description: str, params: Sequence[Param]) -> str:
    register_section(name, description, params, defaults=TRAIN_DEFAULTS)
    _SECTIONS[name] = {p.name: p for p in params}
    return name


def _from_train_defaults(cfg, dotted: str) -> bool:
    """Whether the loaded value of ``dotted`` still comes from ``config/train.yaml``."""
    from aprebot.config.yamlpos import display_path
    from aprebot.paths import config_dir

    shipped = display_path(config_dir() / TRAIN_DEFAULTS)
    return cfg.source(dotted).startswith(shipped + ":")


def _value(cfg, section: str, key: str) -> tuple[Any, bool]:
    """(value, whether it is the shipped default) of ``section.key`` in ``cfg``; the declared
    default when the section is dormant (the [train] extra is not installed)."""
    dotted = f"{section}.{key}"
    if cfg is None or not cfg.has(dotted):
        return _SECTIONS[section][key].default, True
    return cfg.get(dotted), _from_train_defaults(cfg, dotted)


def _settings_class(name: str, section: str, doc: str, *, fields: Sequence[str],
                    run: Mapping[str, tuple[type, Any]] = {}, quick: Mapping[str, Any] | None = None,
                    mirror: Mapping[str, Callable[[Any], Any]] = {}, methods: Mapping[str, Any] = {}) -> type:
    """A frozen dataclass ``name`` with ``fields`` in that order: keys of ``section`` and the run
    fields ``run`` (name → (type, default); no config keys). ``quick`` are the ``--quick`` values,
    ``mirror`` run fields read from other sections of the config (name → f(cfg))."""
    params = _SECTIONS[section]
    spec = []
    for f in fields:
        if f in run:
            kind, default = run[f]
        else:
            p = params[f]
            kind, default = (tuple if p.type is list else p.type), p.default
        spec.append((f, kind, dataclasses.field(default=default)))
    namespace = dict(methods)
    namespace["SECTION"] = section
    namespace["QUICK"] = dict(quick or {})

    def from_config(cls, cfg, *, quick: bool = False, **changes):
        """The settings of the config ``cfg`` (``None``: the declared defaults); ``quick``: the
        ``--quick`` values where ``cfg`` holds the shipped default; ``changes`` override all."""
        values = {}
        for f in fields:
            if f in run:
                value, shipped = (mirror[f](cfg) if f in mirror and cfg is not None else run[f][1]), True
            else:
                value, shipped = _value(cfg, section, f)
            if quick and shipped and f in cls.QUICK:
                value = cls.QUICK[f]
            values[f] = value
        return cls(**{**values, **changes})

    def quick_settings(cls, **changes):
        """The ``--quick`` settings (a tiny run for tests) with ``changes``."""
        return cls(**{**cls.QUICK, **changes})

    namespace["from_config"] = classmethod(from_config)
    namespace["quick"] = classmethod(quick_settings)
    cls = dataclasses.make_dataclass(name, spec, frozen=True, namespace=namespace)
    cls.__doc__ = doc
    cls.__module__ = __name__
    cls.__qualname__ = name
    return cls


def finetune_value(cfg, key: str):
    """``train_detector_finetune.KEY`` of ``cfg`` (its declared default when dormant)."""
    return _value(cfg, FINETUNE, key)[0]


# -- the 2-D detector -------------------------------------------------------------------------

DETECTOR = _section("train_detector", "`aprebot train detector`: the 2-D detector's training (AdamW, linear "
                    "warm-up then cosine decay, weight EMA) and network shape", [
    int_param("epochs", 11, "-", "passes over the training renders (--epochs)", 1),
    int_param("batch", 32, "-", "images per batch", 1),
    float_param("lr", 2e-3, "-", "peak learning rate", 0, 1, lo_open=True),
    float_param("weight_decay", 5e-4, "-", "AdamW weight decay of the weights (not the biases)", 0, 1),
    int_param("warmup_iters", 200, "-", "iterations of linear learning-rate warm-up", 1),
    float_param("ema_decay", 0.999, "-", "decay of the weights' exponential moving average", 0, 1, hi_open=True),
    int_param("threads", 2, "-", "torch threads", 1),
    _bool("bf16", True, "bf16 autocast where the CPU supports it"),
    _ints("channels", (16, 24, 48, 64, 96), "-", "backbone channels at strides 2, 4, 8, 16, 32", 5),
    _ints("head_channels", (32, 48, 48), "-", "head channels at strides 8, 16, 32", 3),
    _ints("imgsz", (384, 224), "px", "input width × height", 2),
    _str("act", "relu", "activation", ("relu", "silu")),
    _bool("stem_block", False, "a residual block at stride 4"),
    int_param("checkpoint_every", 100, "-", "iterations between checkpoints (when the run writes one)", 1),
])

FINETUNE = _section("train_detector_finetune", "`aprebot train detector-finetune`: fine-tuning the shipped "
                    "detector on motion-blurred fast movers (the rest as train_detector; the network's shape is "
                    "the starting model's)", [
    int_param("epochs", 3, "-", "passes over the mixed training renders (--epochs)", 1),
    float_param("lr", 5e-4, "-", "peak learning rate (--lr)", 0, 1, lo_open=True),
    int_param("warmup_iters", 50, "-", "warm-up iterations (--warmup)", 1),
    int_param("checkpoint_every", 50, "-", "iterations between checkpoints (--checkpoint-every)", 1),
])

DetectorTrainSettings = _settings_class(
    "DetectorTrainSettings", DETECTOR,
    """Settings of :func:`aprebot.train.detector.loop.train_model` (section ``train_detector``):
    optimisation, and the network's shape (``channels`` at strides 2, 4, 8, 16, 32;
    ``head_channels`` at 8, 16, 32; input ``imgsz`` width × height, px). Run fields: ``seed``,
    ``init`` (start from this model, an .onnx export or a .pt checkpoint; '' from scratch) and
    ``checkpoint`` (write a checkpoint there every ``checkpoint_every`` iterations and resume from it).""",
    fields=("epochs", "batch", "lr", "weight_decay", "warmup_iters", "ema_decay", "seed", "threads", "bf16",
            "channels", "head_channels", "imgsz", "act", "stem_block", "init", "checkpoint", "checkpoint_every"),
    run={"seed": (int, 0), "init": (str, ""), "checkpoint": (str, "")})

# -- the short-horizon predictor --------------------------------------------------------------

PREDICTOR = _section("train_predictor", "`aprebot train predictor`: the recorded trials and the LSTM's training "
                     "(AdamW, cosine schedule; the history length is prediction.history_steps)", [
    int_param("train_trials", 200, "-", "simulated training trials", 1),
    int_param("eval_per_scenario", 8, "-", "held-out trials per scored scenario (0: no scoring)", 0),
    int_param("val_every", 10, "-", "every this many-th training trial is validation", 2),
    int_param("epochs", 20, "-", "passes over the training samples", 1),
    int_param("batch", 512, "-", "samples per batch", 1),
    int_param("horizon_steps", 10, "-", "steps of the rollout trained on (the model's own outputs fed back)", 1),
    int_param("hidden", 64, "-", "LSTM width", 1),
    int_param("head", 64, "-", "output head width", 1),
    float_param("lr", 2e-3, "-", "peak learning rate", 0, 1, lo_open=True),
    float_param("weight_decay", 1e-5, "-", "AdamW weight decay", 0, 1),
    float_param("hist_weight", 0.5, "-", "weight of the one-step loss over the history against the rollout's", 0),
    float_param("vel_weight", 0.02, "-", "weight of the velocity error against the position error", 0),
])

PredictorRunSettings = _settings_class(
    "PredictorRunSettings", PREDICTOR,
    """How much data and training (section ``train_predictor``): training trials, held-out trials per
    scored scenario, epochs, batch, and every ``val_every``-th trial for validation.""",
    fields=("train_trials", "eval_per_scenario", "epochs", "batch", "val_every"),
    quick={"train_trials": 2, "eval_per_scenario": 0, "epochs": 1, "batch": 256})

PredictorTrainSettings = _settings_class(
    "PredictorTrainSettings", PREDICTOR,
    """Settings of :func:`aprebot.train.predictor.loop.train` (section ``train_predictor``); run fields
    ``history_steps`` (the config's prediction.history_steps) and ``seed``.""",
    fields=("history_steps", "horizon_steps", "hidden", "head", "epochs", "batch", "lr", "weight_decay",
            "hist_weight", "vel_weight", "seed"),
    run={"history_steps": (int, 8), "seed": (int, 0)},
    mirror={"history_steps": lambda cfg: int(cfg.prediction.history_steps)})

# -- the evasive skills and the motion table --------------------------------------------------

SKILLS = _section("train_skills", "`aprebot train skills`: CMA-ES over the skills' phase tables", [
    int_param("generations", 6, "-", "generations of the skills not named below", 1),
    int_param("hop_generations", 34, "-", "generations of the hop", 1),
    int_param("dash_generations", 36, "-", "generations of the dash", 1),
    int_param("backoff_generations", 12, "-", "generations of the back-off", 1),
    int_param("population", 12, "-", "candidates per generation", 2),
    int_param("standing", 2, "-", "standing starts each candidate is scored on", 0),
    int_param("entries", 5, "-", "random entries at nominal dynamics each candidate is scored on", 0),
    int_param("randomised", 5, "-", "random entries under random dynamics each candidate is scored on", 0),
    float_param("sigma0", 0.18, "-", "first CMA-ES step size in the normalised [0, 1] space", 0, 1, lo_open=True),
    int_param("validation", 24, "-", "validation starts per option (the shipped, the best seen, the final mean)", 1),
    int_param("held_out", 40, "-", "held-out starts of the final parameters", 1),
])


def _generations_of(self, name: str) -> int:
    """Generations of the skill ``name``."""
    return {"hop": self.hop_generations, "dash": self.dash_generations,
            "backoff": self.backoff_generations}.get(name, self.generations)


SkillTrainSettings = _settings_class(
    "SkillTrainSettings", SKILLS,
    """CMA-ES per skill (section ``train_skills``): ``generations`` (``hop_generations``,
    ``dash_generations``, ``backoff_generations`` for the movers) of ``population`` candidates, each
    scored on ``standing`` standing starts, ``entries`` random entries at nominal dynamics and
    ``randomised`` under random dynamics (the hop alternates its direction); ``sigma0`` is the first
    step size in the normalised [0, 1] space; ``validation`` starts per option (the shipped, the best
    seen, the final mean), then ``held_out``. Run fields ``seed`` and ``workers`` (processes).""",
    fields=("seed", "generations", "hop_generations", "dash_generations", "backoff_generations", "population",
            "standing", "entries", "randomised", "sigma0", "workers", "validation", "held_out"),
    run={"seed": (int, 0), "workers": (int, 2)},
    quick={"generations": 2, "hop_generations": 2, "dash_generations": 2, "backoff_generations": 2, "population": 3,
           "standing": 1, "entries": 1, "randomised": 0, "validation": 1, "held_out": 1},
    methods={"generations_of": _generations_of})

MOTIONS = _section("train_motions", "`aprebot train motions`: the entry-state bins and motions the motion table "
                   "measures", [
    _floats("vx_m_s", (-0.5, 0.0, 0.5, 1.0), "m/s", "forward commands of the entry bins (body)"),
    _floats("vy_m_s", (-0.5, 0.0, 0.5), "m/s", "lateral commands of the entry bins (body)"),
    _floats("yaw_rate_rad_s", (-1.5, 0.0, 1.5), "rad/s", "yaw rates of the entry bins"),
    int_param("entries", 3, "-", "entries per bin", 1),
    _floats("intensities", (0.6, 1.0), "-", "skill intensities measured"),
    int_param("horizon_ticks", 50, "-", "control ticks recorded after each start", 1),
])

MotionsSettings = _settings_class(
    "MotionsSettings", MOTIONS,
    """What ``aprebot train motions`` measures (section ``train_motions``); run fields ``seed`` and
    ``workers`` (processes).""",
    fields=("seed", "vx_m_s", "vy_m_s", "yaw_rate_rad_s", "entries", "intensities", "horizon_ticks", "workers"),
    run={"seed": (int, 0), "workers": (int, 2)},
    quick={"vx_m_s": (0.0,), "vy_m_s": (0.0,), "yaw_rate_rad_s": (0.0,), "entries": 1, "intensities": (1.0,),
           "horizon_ticks": 20, "workers": 1})

# -- the learned reflex ------------------------------------------------------------------------

REFLEX_ENV = _section("train_reflex_env", "the reflex's training environment (`aprebot train reflex`, the "
                      "distillation and the dodge bench; the threat, β, trigger and prediction settings are the "
                      "tree's own sections)", [
    int_param("decision_ticks", 1, "-", "control ticks per walking decision", 1),
    _floats("lambdas", (1.0, 1.0, 1.0, 0.2, 1.0), "-", "reward weights λ_safe, λ_dir, λ_ene, λ_stab, λ_rec "
            "(stability at 0.2: the tilt of an intended hop is no harm, a fall is r_rec's)", 5),
    float_param("g_floor", 0.25, "-", "floor of the threat scale g(T) of every reward term", 0, 1),
    float_param("ball_fraction", 0.75, "-", "share of the engagements with a ball (the others a stick)", 0, 1),
    _floats("ttc_range_s", (0.35, 1.0), "s", "the obstacle's time to contact when the episode starts", 2),
    float_param("max_episode_s", 3.0, "s", "longest engagement", 0, lo_open=True),
    _bool("randomise", True, "domain randomisation (mass, friction, damping, noise, latency, entry gait)"),
])


def _lookahead(cfg) -> float:
    return cfg.prediction.latency_s if cfg.prediction.enabled else 0.0


ReflexEnvSettings = _settings_class(
    "ReflexEnvSettings", REFLEX_ENV,
    """The reflex environment's knobs (section ``train_reflex_env``: the paper's λ weights, the
    episodes) and the tree's settings it mirrors (run fields read from the tree's sections by
    :meth:`from_config`: the threat, the β band, the reflex's trigger, speed and away share, and the
    prediction's look-ahead: the tree sees each track predicted ``lookahead_s`` ahead, never past
    its closest approach to the robot, as ``PredictingSource``; the env shows the policy the same).""",
    fields=("decision_ticks", "trigger_beta", "threat_alpha", "threat_gamma", "threat_r_safe_m", "threat_epsilon_m",
            "ttc_epsilon_m_s", "beta_low", "beta_high", "reflex_speed_m_s", "away_fraction", "lambdas", "g_floor",
            "ball_fraction", "ttc_range_s", "max_episode_s", "randomise", "lookahead_s"),
    run={"trigger_beta": (float, 0.3), "threat_alpha": (float, 0.5), "threat_gamma": (float, 2.0),
         "threat_r_safe_m": (float, 1.0), "threat_epsilon_m": (float, 0.05), "ttc_epsilon_m_s": (float, 0.001),
         "beta_low": (float, 0.25), "beta_high": (float, 0.6), "reflex_speed_m_s": (float, 1.0),
         "away_fraction": (float, 0.3), "lookahead_s": (float, 0.37)},
    mirror={"trigger_beta": lambda c: c.reflex.trigger_beta, "threat_alpha": lambda c: c.threat.alpha,
            "threat_gamma": lambda c: c.threat.gamma, "threat_r_safe_m": lambda c: c.threat.r_safe_m,
            "threat_epsilon_m": lambda c: c.threat.epsilon_m, "ttc_epsilon_m_s": lambda c: c.threat.ttc_epsilon_m_s,
            "beta_low": lambda c: c.beta.threat_low, "beta_high": lambda c: c.beta.threat_high,
            "reflex_speed_m_s": lambda c: c.reflex.max_speed_m_s, "away_fraction": lambda c: c.reflex.away_fraction,
            "lookahead_s": _lookahead})

_PPO_STOP = [
    int_param("total_steps", 200_000, "-", "environment steps to train (--steps)", 1),
    float_param("budget_s", 3600.0, "s", "wall-time budget over all resumptions (--minutes)", 0, lo_open=True),
]

REFLEX = _section("train_reflex", "`aprebot train reflex`: PPO over the skills (a step is one engagement, one "
                  "plan: the rollouts are episodes and gamma does not matter)", [
    *_PPO_STOP,
    int_param("n_steps", 256, "-", "steps per environment per rollout", 1),
    int_param("batch_size", 128, "-", "minibatch size", 1),
    int_param("n_epochs", 10, "-", "passes over each rollout", 1),
    float_param("learning_rate", 3e-4, "-", "Adam learning rate", 0, 1, lo_open=True),
    float_param("gamma", 0.0, "-", "discount", 0, 1),
    float_param("ent_coef", 0.005, "-", "entropy bonus", 0),
    int_param("hidden", 64, "-", "width of the two hidden layers", 1),
    int_param("checkpoint_every", 2, "-", "rollouts between checkpoints", 1),
    int_param("eval_episodes", 300, "-", "held-out engagements scored at the end", 1),
    float_param("walk_bias", 0.5, "-", "'keep walking' starts this much above the skills (the analytic reflex)"),
    float_param("log_std_init", -0.5, "-", "log σ of the first exploration noise"),
])

ReflexTrainSettings = _settings_class(
    "ReflexTrainSettings", REFLEX,
    """PPO settings (section ``train_reflex``). A step is one engagement (one plan), so the rollouts
    are episodes and ``gamma`` does not matter; ``walk_bias`` starts the policy at the analytic
    reflex ("keep walking" scores that much above the skills), ``log_std_init`` narrows the first
    exploration. Run fields ``seed`` and ``n_envs`` (environment processes, --envs).""",
    fields=("seed", "total_steps", "budget_s", "n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate",
            "gamma", "ent_coef", "hidden", "checkpoint_every", "eval_episodes", "walk_bias", "log_std_init"),
    run={"seed": (int, 0), "n_envs": (int, 2)},
    quick={"total_steps": 256, "budget_s": 90.0, "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 2,
           "hidden": 16, "checkpoint_every": 1, "eval_episodes": 10})

DISTILL = _section("train_distill", "`aprebot train reflex --teacher planned`: the chooser cloned from the "
                   "planned reflex", [
    int_param("episodes", 1500, "-", "teacher engagements collected", 1),
    float_param("val_share", 0.15, "-", "share of the samples held out", 0, 1, lo_open=True, hi_open=True),
    int_param("epochs", 300, "-", "full-batch Adam epochs", 1),
    int_param("hidden", 64, "-", "width of the two hidden layers", 1),
    float_param("lr", 3e-3, "-", "Adam learning rate", 0, 1, lo_open=True),
])

DistillSettings = _settings_class(
    "DistillSettings", DISTILL,
    """Behaviour cloning of the planned reflex (section ``train_distill``); run fields ``seed`` and
    ``workers`` (collecting processes, --envs).""",
    fields=("seed", "episodes", "val_share", "epochs", "hidden", "lr", "workers"),
    run={"seed": (int, 0), "workers": (int, 2)},
    quick={"episodes": 16, "epochs": 5, "workers": 1})

# -- the Omni baseline ------------------------------------------------------------------------

OMNI_ENV = _section("train_omni_env", "the Omni baseline's training environment (`aprebot train omni`; the "
                    "reflex environment's settings are train_reflex_env's)", [
    int_param("decision_ticks", 2, "-", "control ticks per decision", 1),
    int_param("rays", 4000, "-", "random LiDAR rays per frame (the reduced pattern)", 1),
    float_param("lidar_rate_hz", 20.0, "Hz", "LiDAR frame rate", 0, lo_open=True),
    float_param("range_noise_m", 0.02, "m", "range noise σ of a LiDAR return", 0),
    _floats("lidar_mount_m", (0.0, 0.0, 0.10), "m", "the LiDAR's position on the base (body)", 3),
    float_param("ground_cut_m", 0.1, "m", "points lower than this above the floor are dropped", 0),
    float_param("max_speed_m_s", 1.0, "m/s", "the action's scale: planar speed of a full command", 0, lo_open=True),
    float_param("cmd_cost", 0.02, "-", "cost of the command per decision: cmd_cost·‖a‖²", 0),
    float_param("ball_fraction", 0.45, "-", "share of the engagements with a ball", 0, 1),
    float_param("stick_fraction", 0.2, "-", "share with a stick (the rest: a person walking at the robot)", 0, 1),
    _floats("ttc_range_s", (0.8, 2.0), "s", "a ball's or a stick's time to contact at the start", 2),
    _floats("human_ttc_range_s", (1.5, 3.5), "s", "a person's time to contact at the start", 2),
    float_param("max_episode_s", 4.5, "s", "longest engagement", 0, lo_open=True),
    _bool("randomise", True, "domain randomisation (mass, friction, damping, entry gait)"),
    float_param("distractor_fraction", 0.35, "-", "share of the episodes with no threat: a person walking past or "
                "standing, or a ball at rest, in view (--distractors)", 0, 1, hi_open=True),
    float_param("distractor_s", 3.0, "s", "length of an episode with no threat", 0, lo_open=True),
    float_param("still_cost", 0.5, "-", "with no threat (a distractor, or the obstacle passed): cost of commanding "
                "motion per decision, still_cost·‖a‖²", 0),
    float_param("tail_s", 3.0, "s", "the policy stays in control at most this long after the obstacle passed "
                "(or after max_episode_s when it never does)", 0, lo_open=True),
    float_param("settle_speed_m_s", 0.3, "m/s", "base speed ‖v‖ (3-D) under which the robot is still (the "
                "missions' mission.recover_speed_m_s)", 0, lo_open=True),
    float_param("settle_hold_s", 1.0, "s", "still this long after the pass ends the episode, settled", 0,
                lo_open=True),
    float_param("settle_bonus", 3.0, "-", "reward of an episode that ends settled; one that ends moving (tail_s "
                "out, a no-threat episode moving at its end) pays it", 0),
])

OmniEnvSettings = _settings_class(
    "OmniEnvSettings", OMNI_ENV, """The Omni environment's knobs (section ``train_omni_env``).""",
    fields=tuple(_SECTIONS[OMNI_ENV]))

OMNI = _section("train_omni", "`aprebot train omni`: PPO on the point cloud through the PD-RiskNet-style encoder", [
    int_param("total_steps", 2_000_000, "-", "PPO steps, 40 ms decisions (--steps)", 1),
    _PPO_STOP[1],
    int_param("n_steps", 1024, "-", "steps per environment per rollout", 1),
    int_param("batch_size", 256, "-", "minibatch size", 1),
    int_param("n_epochs", 5, "-", "passes over each rollout", 1),
    float_param("learning_rate", 3e-4, "-", "Adam learning rate", 0, 1, lo_open=True),
    float_param("gamma", 0.98, "-", "discount", 0, 1),
    float_param("gae_lambda", 0.95, "-", "GAE λ", 0, 1),
    float_param("ent_coef", 0.0, "-", "entropy bonus", 0),
    int_param("width", 32, "-", "per-point MLP width", 1),
    int_param("code", 64, "-", "history code of each point set", 1),
    int_param("hidden", 64, "-", "width of the actor's and critic's two hidden layers", 1),
    float_param("log_std_init", -0.7, "-", "log σ of the first exploration noise"),
    int_param("checkpoint_every", 2, "-", "rollouts between checkpoints", 1),
    int_param("eval_episodes", 200, "-", "held-out engagements scored at the end", 1),
])

OmniTrainSettings = _settings_class(
    "OmniTrainSettings", OMNI,
    """PPO settings of the Omni baseline (section ``train_omni``); run fields ``seed`` and ``n_envs``
    (environment processes, --envs).""",
    fields=("seed", "total_steps", "budget_s", "n_envs", "n_steps", "batch_size", "n_epochs", "learning_rate",
            "gamma", "gae_lambda", "ent_coef", "width", "code", "hidden", "log_std_init", "checkpoint_every",
            "eval_episodes"),
    run={"seed": (int, 0), "n_envs": (int, 2)},
    quick={"total_steps": 256, "budget_s": 60.0, "n_envs": 1, "n_steps": 128, "batch_size": 64, "n_epochs": 1,
           "width": 8, "code": 8, "hidden": 16, "checkpoint_every": 1, "eval_episodes": 4})
