"""``python -m microcmm``: the same as the ``microcmm`` console script."""

import sys

from .cli import main

sys.exit(main())
