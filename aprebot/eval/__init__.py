"""Evaluation (needs the [sim] and [eval] extras): one trial, campaigns, metrics, perception scoring, plots, benches, the point-robot rehearsal."""
