"""``python -m master``: the operator-side arm as a soft real-time process."""

import sys

from teleop.sideproc import main

sys.exit(main("master"))
