"""Alg. 1, LiDAR omnidirectional scanning: registration and clustering (frontend), association and Kalman tracking (tracker), the perception mode (pipeline)."""
