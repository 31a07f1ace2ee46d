# Ablation "w/o Reorient." (paper Tab. II): APREBot (aprebot.yaml) with reorientation removed, so
# the heading is held: the heading subtree keeps only Scan (zero yaw request). Neither Reorient
# (the turn toward a target the camera does not see) nor Track (the same threat-gap turn
# k_psi·[T^L_max − T^C]₊·wrap(φ − ψ), plus centring, while the camera sees it) is left, so the robot
# never turns toward a target. Everything else is aprebot.yaml's: threat assessment, target
# switching, retreat and the beta-blended reflex (tests/test_ablation_diff.py checks it).
description: "APREBot without reorientation: heading held"
extends: aprebot.yaml
name: APREBot w/o reorientation
subtrees:
  heading:
    type: Selector
    name: Heading
    children:
      - type: Scan
        name: Scan
