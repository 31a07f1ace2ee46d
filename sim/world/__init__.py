"""The physics of a trial: its MuJoCo scene, the Go2 model, its walking stack and the skill player."""
