"""Core types of the runtime: messages, sensor frames, transforms, blackboard keys, logging, the frame/track codec."""
