# Several independent problems: each must be reported.
descripton: "typo in a top-level key"
root:
  type: Sequence
  children:
    - type: TestLef
    - type: TestYawRateSaturation
      name: Yaw limit
      max_rate_rad_s: -1
      child: {type: TestLeaf, gain: fast}
    - type: Subtree
      tree: evdae
    - type: TestLeaf
      child: {type: TestLeaf}
subtrees:
  evade:
    type: TestLeaf
    gian: 1.0
