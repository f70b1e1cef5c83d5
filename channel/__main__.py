"""``python -m channel``: the delaying network between master and slave."""

import sys

import common.runtime.blas  # noqa: F401  (before numpy: one BLAS thread)
from channel.process import main

sys.exit(main())
