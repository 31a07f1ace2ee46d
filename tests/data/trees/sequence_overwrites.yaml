# Broken on purpose (tests/test_tree_loader.py): a Sequence runs Reorient and then Scan in the
# same tick, so Scan's zero silently overwrites every turn request.
root:
  type: Sequence
  children:
    - type: ReadPerception
    - type: ThreatAssessment
    - type: TargetHysteresis
      child: {type: SelectMostThreatening}
    - type: FuseTarget
    - type: Parallel
      children:
        - type: YawRateSaturation
          child:
            type: Sequence
            name: Turn then scan
            children: [{type: Reorient}, {type: Scan}]
        - type: Subtree
          tree: evade
subtrees:
  evade:
    type: BetaBlend
    child:
      type: Sequence
      children: [{type: BetaSchedule}, {type: Parallel, children: [{type: NavigateRetreat}, {type: ReflexEvade}]}]
