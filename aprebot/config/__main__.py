"""``python -m aprebot.config``: regenerate ``config/default.yaml`` and ``config/sim.yaml`` from the schema."""

from aprebot.config import write_defaults

for path in write_defaults():
    print(f"wrote {path}")
