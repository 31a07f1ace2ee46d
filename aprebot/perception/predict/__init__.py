"""Short-horizon prediction of obstacle tracks (paper Sec. IV-B): a per-track history, an LSTM
one-step model (ONNX, run by onnxruntime) rolled out to the horizon, a constant-velocity
fallback, and :class:`~aprebot.perception.predict.source.PredictingSource`, which hands the tree
the tracks predicted forward by the measured perception + actuation latency."""
