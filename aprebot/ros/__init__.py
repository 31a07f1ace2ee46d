"""The ROS 2 boundary (the ``aprebot[ros]`` extra): ROS 2 messages ↔ APREBot frames
(:mod:`aprebot.ros.convert`: Livox point clouds, RealSense aligned RGB-D and camera info, odometry,
velocity commands, static TF, CDR and message definitions for MCAP) and sensor ↔ host time
(:mod:`aprebot.ros.clock`). Only this package imports rosbags; the runtime (core, perception,
decision) never imports it, so ``pip install aprebot`` runs without ROS.
"""
