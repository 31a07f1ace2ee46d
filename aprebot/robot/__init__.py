"""The robot interface a backend implements (simulator or real Go2), the mission loop, and the platform config."""
