"""Alg. 2, RGB-D active focusing: detector, ByteTrack, depth BFS segmentation, 3-D state (state), the perception mode (pipeline)."""
