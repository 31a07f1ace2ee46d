# A valid test tree: the same subtree used twice, parameters from literals, config and defaults.
# Used by tests/test_tree_loader.py.
description: "Two guarded copies of one subtree"
root:
  type: Sequence
  name: Main
  children:
    - type: TestWriter
      name: Write target
    - type: Subtree
      tree: guarded
      name: First copy
    - type: Subtree
      tree: guarded
subtrees:
  guarded:
    type: TestYawRateSaturation
    name: Yaw limit
    max_rate_rad_s: $limits.yaw_rate
    child:
      type: Sequence
      children:
        - type: TestLeaf
          name: Count
          gain: 2
        - type: TestReader
          name: Read target
