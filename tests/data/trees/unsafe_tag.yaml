# A tree file trying to run code through a python tag: must be refused.
root:
  type: TestLeaf
  gain: !!python/object/apply:os.system "touch UNSAFE_TAG_RAN"
