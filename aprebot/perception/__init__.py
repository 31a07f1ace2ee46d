"""Perception sources: sensor frames and odometry in, one :class:`aprebot.core.messages.Perception` out.

A source is built by name (``--perception MODE``) through :mod:`aprebot.perception.modes`. Every
source has the same ``update(t_s, odometry, lidar, rgbd)`` call; the mission loop calls it once
per control tick with whatever frames arrived (None when none did). ``lidar/`` is Alg. 1,
``camera/`` Alg. 2, ``fusion`` joins them, ``privileged`` is the ground-truth oracle.
"""
