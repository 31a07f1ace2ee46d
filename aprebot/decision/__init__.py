"""The decision layer: threat (Eq. 1), the controller, the behaviour tree (tree/) and the reflex (reflex/)."""
