# Ablation "w/o Reorient." (paper Tab. II): APREBot (aprebot.yaml) with active reorientation removed.
# The robot never turns toward a target the camera does not see; it only keeps a target that
# happens to be in view centred (track) and otherwise holds heading (scan). Everything else is
# aprebot.yaml's: threat assessment, target switching, yielding turns to the reflex, retreat and
# the beta-blended reflex.
description: "APREBot without active reorientation"
extends: aprebot.yaml
name: APREBot w/o reorientation
subtrees:
  heading:
    type: Selector
    name: Heading
    children:
      - type: Track
        name: Track
      - type: Scan
        name: Scan
