# Ablation "w/o Threat" (paper Tab. II): APREBot (aprebot.yaml) with threat-aware scheduling
# replaced by a fixed TTC rule wherever aprebot.yaml reads Eq. 1's threat. The target is the track
# with the shortest time to contact (under ttc_rule.engage_ttc_s), switched on 1/TTC; Track and
# Reorient turn at their constant gains, not scaled by the threat gap [T^L_max − T^C]₊; the robot
# retreats at a fixed speed once TTC <= ttc_rule.retreat_ttc_s and hands over fully to the reflex
# once TTC <= ttc_rule.reflex_ttc_s. Everything else is aprebot.yaml's (tests/test_ablation_diff.py
# checks it).
description: "APREBot with a fixed TTC rule instead of threat-aware scheduling"
extends: aprebot.yaml
name: APREBot w/o threat
subtrees:
  target:
    type: TargetHysteresis
    name: Target switching
    switch_ticks: $target.switch_ticks
    switch_margin: $target.switch_margin
    rank_by: ttc
    child:
      type: SelectMostThreatening
      name: Shortest TTC
      rank_by: ttc
      engage_ttc_s: $ttc_rule.engage_ttc_s
  heading:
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
  beta:
    type: TTCSchedule
    name: TTC switch
    reflex_ttc_s: $ttc_rule.reflex_ttc_s
  retreat:
    type: NavigateRetreat
    name: Retreat
    mode: ttc
