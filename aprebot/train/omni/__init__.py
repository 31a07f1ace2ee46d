"""Training of the Omni baseline (a PD-RiskNet re-implementation, PPO on CPU)."""
