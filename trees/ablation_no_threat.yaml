# Ablation "w/o Threat" (paper Tab. II): threat-aware scheduling replaced by a fixed TTC rule.
# The target is the track with the shortest time to contact (under ttc_rule.engage_ttc_s);
# reorientation turns at a constant heading gain; the robot retreats at a fixed speed once
# TTC <= ttc_rule.retreat_ttc_s and hands over fully to the reflex once TTC <= ttc_rule.reflex_ttc_s.
description: "APREBot with a fixed TTC rule instead of threat-aware scheduling"
root:
  type: Sequence
  name: APREBot w/o threat
  children:
    - type: Sequence
      name: Perceive
      children:
        - type: ReadPerception
          name: Read perception
        - type: ThreatAssessment
          name: TTC
        - type: TargetHysteresis
          name: Target switching
          rank_by: ttc
          child:
            type: SelectMostThreatening
            name: Shortest TTC
            rank_by: ttc
            engage_ttc_s: $ttc_rule.engage_ttc_s
        - type: FuseTarget
          name: Fuse target
    - type: Parallel
      name: Act
      policy: all
      children:
        - type: YawRateSaturation
          name: Yaw limit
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
                  use_threat_gap: false
                - type: Reorient
                  name: Reorient
                  use_threat_gap: false
                - type: Scan
                  name: Scan
        - type: TTCBlend
          name: TTC switch
          reflex_ttc_s: $ttc_rule.reflex_ttc_s
          child:
            type: Parallel
            name: Evade
            children:
              - type: NavigateRetreat
                name: Retreat
                mode: ttc
              - type: ReflexEvade
                name: Reflex
