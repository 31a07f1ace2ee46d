"""Training of the short-horizon LSTM predictor (`aprebot train predictor`)."""
