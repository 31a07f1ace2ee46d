"""The dodgeability oracle: reference motions and the fork-and-roll-out test of whether a trial was winnable."""
