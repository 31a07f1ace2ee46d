# Broken on purpose (tests/test_tree_loader.py): two branches of one Parallel each saturate a
# yaw request, so two nodes write the yaw-rate command (and two the request) in the same tick.
root:
  type: Sequence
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
          name: Heading limit
          child:
            type: Selector
            name: Heading
            children: [{type: Track}, {type: Scan}]
        - type: BetaBlend
          child:
            type: Sequence
            children: [{type: BetaSchedule}, {type: Parallel, children: [{type: NavigateRetreat}, {type: ReflexEvade}]}]
        - type: YawRateSaturation
          name: Reorient limit
          child: {type: Reorient}
