# APREBot: threat-aware active perception and reflexive evasion (paper Sec. III-IV, docs/design.md §2-3).
# Perceive writes the blackboard: tracks, their threat (Eq. 1), the engaged target with
# switching hysteresis, and its fused state (the camera's while it sees it). Act then turns the
# camera toward the target (reorient), keeps it in view (track) or holds heading (scan) — turning
# yields while a fast engagement is on (a skill owns the legs, or the target's TTC is under
# reflex.horizon_s) — and evades: beta = g(T) is scheduled, navigation retreat and the reflex
# read it, and the blend weighs their commands by it.
# The subtrees are the parts the ablations (ablation_*.yaml, which extend this file) replace.
# A "$section.key" value reads that key of the config (config/default.yaml, --config, --set).
description: "APREBot: scan, reorient, track, retreat and reflex-evade, blended by beta = g(T)"
root:
  type: Sequence
  name: APREBot
  children:
    - type: Sequence
      name: Perceive
      children:
        - type: ReadPerception
          name: Read perception
        - type: ThreatAssessment
          name: Threat levels
        - type: Subtree
          tree: target
        - type: FuseTarget
          name: Fuse target
    - type: Parallel
      name: Act
      policy: all
      children:
        - type: YawRateSaturation
          name: Yaw limit
          max_rate_rad_s: $reorient.max_yaw_rate_rad_s
          child:
            type: YieldToReflex
            name: Yield to reflex
            horizon_s: $reflex.horizon_s
            child:
              type: Subtree
              tree: heading
        - type: BetaBlend
          name: Beta blend
          child:
            type: Sequence
            name: Evade
            children:
              - type: Subtree
                tree: beta
              - type: Parallel
                name: Retreat and reflex
                policy: all
                children:
                  - type: Subtree
                    tree: retreat
                  - type: ReflexEvade
                    name: Reflex
                    policy: $reflex.policy
subtrees:
  # which track is engaged: the most threatening, switched with hysteresis
  target:
    type: TargetHysteresis
    name: Target switching
    switch_ticks: $target.switch_ticks
    switch_margin: $target.switch_margin
    child:
      type: SelectMostThreatening
      name: Most threatening
      rank_by: threat
  # how the camera is turned: the first that runs or succeeds
  heading:
    type: Selector
    name: Heading
    children:
      - type: Track
        name: Track
      - type: Reorient
        name: Reorient
      - type: Scan
        name: Scan
  # beta, written before the retreat and the reflex read it
  beta:
    type: BetaSchedule
    name: Beta
    schedule: $beta.schedule
    threat_low: $beta.threat_low
    threat_high: $beta.threat_high
  retreat:
    type: NavigateRetreat
    name: Retreat
