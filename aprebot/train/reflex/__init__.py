"""The learned reflex: its PPO environment and training (`aprebot train reflex`)."""
