"""``python -m toolkit.compare TASK ...``: the ``desn compare`` command on its own."""

import sys

from ._cli import main

sys.exit(main())
