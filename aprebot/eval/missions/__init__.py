"""Closed-loop missions measured: trial wiring, campaigns (local or Ray), the paper's metrics, their plots."""
