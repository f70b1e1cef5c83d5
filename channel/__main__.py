"""``python -m channel``: the delaying network between master and slave."""

import sys

import teleop  # noqa: F401  (before numpy: one BLAS thread, see teleop/__init__)
from channel.process import main

sys.exit(main())
