# Broken on purpose (tests/test_tree_loader.py): the heading leaves are under a Parallel, not a
# Selector, so Track, Reorient and Scan all run each tick and overwrite each other's yaw request.
description: "heading alternatives wrongly in parallel"
root:
  type: Sequence
  name: APREBot
  children:
    - type: Sequence
      name: Perceive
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
          name: Yaw limit
          child:
            type: Parallel
            name: Heading
            children:
              - type: Track
              - type: Reorient
              - type: Scan
        - type: BetaBlend
          child:
            type: Sequence
            name: Evade
            children:
              - type: BetaSchedule
              - {type: Parallel, children: [{type: NavigateRetreat}, {type: ReflexEvade}]}
