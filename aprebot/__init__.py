"""APREBot: active perception and reflexive evasion for the Unitree Go2."""
