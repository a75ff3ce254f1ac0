"""``python -m microcmm.cli``: the same as the ``microcmm`` console script."""

import sys

from . import main

sys.exit(main())
