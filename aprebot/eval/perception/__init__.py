"""Perception measured against the simulator's truth: LiDAR tracks, fast movers from their release, the predictor."""
