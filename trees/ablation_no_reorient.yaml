# Ablation "w/o Reorient." (paper Tab. II): APREBot with active reorientation removed.
# The robot never turns toward a target the camera does not see; it only keeps a target that
# happens to be in view centred (track) and otherwise holds heading (scan). Threat assessment,
# target switching, yielding turns to the reflex, retreat and the beta-blended reflex are unchanged.
description: "APREBot without active reorientation"
root:
  type: Sequence
  name: APREBot w/o reorientation
  children:
    - type: Sequence
      name: Perceive
      children:
        - type: ReadPerception
          name: Read perception
        - type: ThreatAssessment
          name: Threat levels
        - type: TargetHysteresis
          name: Target switching
          switch_ticks: $target.switch_ticks
          switch_margin: $target.switch_margin
          child:
            type: SelectMostThreatening
            name: Most threatening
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
              type: Selector
              name: Heading
              children:
                - type: Track
                  name: Track
                - type: Scan
                  name: Scan
        - type: BetaBlend
          name: Beta blend
          child:
            type: Parallel
            name: Evade
            children:
              - type: NavigateRetreat
                name: Retreat
              - type: ReflexEvade
                name: Reflex
