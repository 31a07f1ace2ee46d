# Broken on purpose (tests/test_tree_loader.py): it turns toward targets but nothing writes the
# planar velocity command the robot reads (no BetaBlend).
root:
  type: Sequence
  name: Turn only
  children:
    - type: ReadPerception
    - type: ThreatAssessment
    - type: TargetHysteresis
      child: {type: SelectMostThreatening}
    - type: FuseTarget
    - type: YawRateSaturation
      child:
        type: Selector
        children: [{type: Reorient}, {type: Scan}]
