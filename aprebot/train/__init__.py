"""Training (needs the [train] extra): the detector; the predictor and reflex of later stages."""
