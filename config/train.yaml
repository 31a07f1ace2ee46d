# APREBot training configuration (train.yaml): the parameters only `aprebot train` reads
# (installed with the [train] extra; a runtime-only install neither needs nor refuses them).
#
# Loaded after config/default.yaml and validated the same way; override with --config or
# --set like any other key. Each line reads `key: value  # [unit] description`.
# Generated from the schema: `python -m aprebot.config` rewrites it.

# `aprebot train detector`: the 2-D detector's training (AdamW, linear warm-up then cosine decay, weight EMA) and network shape
train_detector:
  epochs: 11                          # [-] passes over the training renders (--epochs)
  batch: 32                           # [-] images per batch
  lr: 0.002                           # [-] peak learning rate
  weight_decay: 0.0005                # [-] AdamW weight decay of the weights (not the biases)
  warmup_iters: 200                   # [-] iterations of linear learning-rate warm-up
  ema_decay: 0.999                    # [-] decay of the weights' exponential moving average
  threads: 2                          # [-] torch threads
  bf16: true                          # [-] bf16 autocast where the CPU supports it
  channels: [16, 24, 48, 64, 96]      # [-] backbone channels at strides 2, 4, 8, 16, 32
  head_channels: [32, 48, 48]         # [-] head channels at strides 8, 16, 32
  imgsz: [384, 224]                   # [px] input width × height
  act: relu                           # [-] activation
  stem_block: false                   # [-] a residual block at stride 4
  checkpoint_every: 100               # [-] iterations between checkpoints (when the run writes one)

# `aprebot train detector-finetune`: fine-tuning the shipped detector on motion-blurred fast movers (the rest as train_detector; the network's shape is the starting model's)
train_detector_finetune:
  epochs: 3                           # [-] passes over the mixed training renders (--epochs)
  lr: 0.0005                          # [-] peak learning rate (--lr)
  warmup_iters: 50                    # [-] warm-up iterations (--warmup)
  checkpoint_every: 50                # [-] iterations between checkpoints (--checkpoint-every)

# `aprebot train predictor`: the recorded trials and the LSTM's training (AdamW, cosine schedule; the history length is prediction.history_steps)
train_predictor:
  train_trials: 200                   # [-] simulated training trials
  eval_per_scenario: 8                # [-] held-out trials per scored scenario (0: no scoring)
  val_every: 10                       # [-] every this many-th training trial is validation
  epochs: 20                          # [-] passes over the training samples
  batch: 512                          # [-] samples per batch
  horizon_steps: 10                   # [-] steps of the rollout trained on (the model's own outputs fed back)
  hidden: 64                          # [-] LSTM width
  head: 64                            # [-] output head width
  lr: 0.002                           # [-] peak learning rate
  weight_decay: 1.0e-05               # [-] AdamW weight decay
  hist_weight: 0.5                    # [-] weight of the one-step loss over the history against the rollout's
  vel_weight: 0.02                    # [-] weight of the velocity error against the position error

# `aprebot train skills`: CMA-ES over the skills' phase tables
train_skills:
  generations: 6                      # [-] generations of the skills not named below
  hop_generations: 34                 # [-] generations of the hop
  dash_generations: 36                # [-] generations of the dash
  backoff_generations: 12             # [-] generations of the back-off
  population: 12                      # [-] candidates per generation
  standing: 2                         # [-] standing starts each candidate is scored on
  entries: 5                          # [-] random entries at nominal dynamics each candidate is scored on
  randomised: 5                       # [-] random entries under random dynamics each candidate is scored on
  sigma0: 0.18                        # [-] first CMA-ES step size in the normalised [0, 1] space
  validation: 24                      # [-] validation starts per option (the shipped, the best seen, the final mean)
  held_out: 40                        # [-] held-out starts of the final parameters

# `aprebot train motions`: the entry-state bins and motions the motion table measures
train_motions:
  vx_m_s: [-0.5, 0.0, 0.5, 1.0]       # [m/s] forward commands of the entry bins (body)
  vy_m_s: [-0.5, 0.0, 0.5]            # [m/s] lateral commands of the entry bins (body)
  yaw_rate_rad_s: [-1.5, 0.0, 1.5]    # [rad/s] yaw rates of the entry bins
  entries: 3                          # [-] entries per bin
  intensities: [0.6, 1.0]             # [-] skill intensities measured
  horizon_ticks: 50                   # [-] control ticks recorded after each start

# the reflex's training environment (`aprebot train reflex`, the distillation and the dodge bench; the threat, β, trigger and prediction settings are the tree's own sections)
train_reflex_env:
  decision_ticks: 1                   # [-] control ticks per walking decision
  lambdas: [1.0, 1.0, 1.0, 0.2, 1.0]  # [-] reward weights λ_safe, λ_dir, λ_ene, λ_stab, λ_rec (stability at 0.2: the tilt of an intended hop is no harm, a fall is r_rec's)
  g_floor: 0.25                       # [-] floor of the threat scale g(T) of every reward term
  ball_fraction: 0.75                 # [-] share of the engagements with a ball (the others a stick)
  ttc_range_s: [0.35, 1.0]            # [s] the obstacle's time to contact when the episode starts
  max_episode_s: 3.0                  # [s] longest engagement
  randomise: true                     # [-] domain randomisation (mass, friction, damping, noise, latency, entry gait)

# `aprebot train reflex`: PPO over the skills (a step is one engagement, one plan: the rollouts are episodes and gamma does not matter)
train_reflex:
  total_steps: 200000                 # [-] environment steps to train (--steps)
  budget_s: 3600.0                    # [s] wall-time budget over all resumptions (--minutes)
  n_steps: 256                        # [-] steps per environment per rollout
  batch_size: 128                     # [-] minibatch size
  n_epochs: 10                        # [-] passes over each rollout
  learning_rate: 0.0003               # [-] Adam learning rate
  gamma: 0.0                          # [-] discount
  ent_coef: 0.005                     # [-] entropy bonus
  hidden: 64                          # [-] width of the two hidden layers
  checkpoint_every: 2                 # [-] rollouts between checkpoints
  eval_episodes: 300                  # [-] held-out engagements scored at the end
  walk_bias: 0.5                      # [-] 'keep walking' starts this much above the skills (the analytic reflex)
  log_std_init: -0.5                  # [-] log σ of the first exploration noise

# `aprebot train reflex --teacher planned`: the chooser cloned from the planned reflex
train_distill:
  episodes: 1500                      # [-] teacher engagements collected
  val_share: 0.15                     # [-] share of the samples held out
  epochs: 300                         # [-] full-batch Adam epochs
  hidden: 64                          # [-] width of the two hidden layers
  lr: 0.003                           # [-] Adam learning rate

# the Omni baseline's training environment (`aprebot train omni`; the reflex environment's settings are train_reflex_env's)
train_omni_env:
  decision_ticks: 2                   # [-] control ticks per decision
  rays: 4000                          # [-] random LiDAR rays per frame (the reduced pattern)
  lidar_rate_hz: 20.0                 # [Hz] LiDAR frame rate
  range_noise_m: 0.02                 # [m] range noise σ of a LiDAR return
  lidar_mount_m: [0.0, 0.0, 0.1]      # [m] the LiDAR's position on the base (body)
  ground_cut_m: 0.1                   # [m] points lower than this above the floor are dropped
  max_speed_m_s: 1.0                  # [m/s] the action's scale: planar speed of a full command
  cmd_cost: 0.02                      # [-] cost of the command per decision: cmd_cost·‖a‖²
  ball_fraction: 0.45                 # [-] share of the engagements with a ball
  stick_fraction: 0.2                 # [-] share with a stick (the rest: a person walking at the robot)
  ttc_range_s: [0.8, 2.0]             # [s] a ball's or a stick's time to contact at the start
  human_ttc_range_s: [1.5, 3.5]       # [s] a person's time to contact at the start
  max_episode_s: 4.5                  # [s] longest engagement
  randomise: true                     # [-] domain randomisation (mass, friction, damping, entry gait)
  distractor_fraction: 0.35           # [-] share of the episodes with no threat: a person walking past or standing, or a ball at rest, in view (--distractors)
  distractor_s: 3.0                   # [s] length of an episode with no threat
  still_cost: 0.5                     # [-] with no threat (a distractor, or the obstacle passed): cost of commanding motion per decision, still_cost·‖a‖²
  tail_s: 3.0                         # [s] the policy stays in control at most this long after the obstacle passed (or after max_episode_s when it never does)
  settle_speed_m_s: 0.3               # [m/s] base speed ‖v‖ (3-D) under which the robot is still (the missions' mission.recover_speed_m_s)
  settle_hold_s: 1.0                  # [s] still this long after the pass ends the episode, settled
  settle_bonus: 3.0                   # [-] reward of an episode that ends settled; one that ends moving (tail_s out, a no-threat episode moving at its end) pays it

# `aprebot train omni`: PPO on the point cloud through the PD-RiskNet-style encoder
train_omni:
  total_steps: 2000000                # [-] PPO steps, 40 ms decisions (--steps)
  budget_s: 3600.0                    # [s] wall-time budget over all resumptions (--minutes)
  n_steps: 1024                       # [-] steps per environment per rollout
  batch_size: 256                     # [-] minibatch size
  n_epochs: 5                         # [-] passes over each rollout
  learning_rate: 0.0003               # [-] Adam learning rate
  gamma: 0.98                         # [-] discount
  gae_lambda: 0.95                    # [-] GAE λ
  ent_coef: 0.0                       # [-] entropy bonus
  width: 32                           # [-] per-point MLP width
  code: 64                            # [-] history code of each point set
  hidden: 64                          # [-] width of the actor's and critic's two hidden layers
  log_std_init: -0.7                  # [-] log σ of the first exploration noise
  checkpoint_every: 2                 # [-] rollouts between checkpoints
  eval_episodes: 200                  # [-] held-out engagements scored at the end
