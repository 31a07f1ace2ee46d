"""Benchmarks that print figures (never timed unit tests): tree tick, closed-loop simulation, perception latency."""
