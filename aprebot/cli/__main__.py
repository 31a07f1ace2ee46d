"""``python -m aprebot.cli``: the ``aprebot`` command."""

import sys

from aprebot.cli.main import main

sys.exit(main())
