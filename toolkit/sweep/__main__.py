"""``python -m toolkit.sweep FILE.toml [--out DIR] [--workers N] [--scheduler ADDRESS]``."""

import sys

from toolkit.sweep._cli import main

if __name__ == "__main__":  # spawned workers re-import this module: do nothing then
    sys.exit(main())
