"""``python -m master``: the operator-side arm as a soft real-time process."""

import sys

import common.runtime.blas  # noqa: F401  (before numpy: one BLAS thread)
from master.process import main

sys.exit(main())
