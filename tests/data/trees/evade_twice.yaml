# Broken on purpose (tests/test_tree_loader.py): one subtree used twice under a Parallel, so
# each of its nodes writes its keys twice in one tick.
root:
  type: Sequence
  children:
    - type: ReadPerception
    - type: ThreatAssessment
    - type: TargetHysteresis
      child: {type: SelectMostThreatening}
    - type: FuseTarget
    - type: Parallel
      name: Act
      children:
        - type: YawRateSaturation
          child: {type: Scan}
        - type: Subtree
          tree: evade
        - type: Subtree
          tree: evade
subtrees:
  evade:
    type: BetaBlend
    child:
      type: Sequence
      children: [{type: BetaSchedule}, {type: Parallel, children: [{type: NavigateRetreat}, {type: ReflexEvade}]}]
