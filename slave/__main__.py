"""``python -m slave``: the underwater arm as a soft real-time process."""

import sys

import common.runtime.blas  # noqa: F401  (before numpy: one BLAS thread)
from slave.process import main

sys.exit(main())
