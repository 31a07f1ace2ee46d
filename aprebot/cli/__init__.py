"""The aprebot command: one module per command group."""
