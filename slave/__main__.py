"""``python -m slave``: the underwater arm as a soft real-time process."""

import sys

from teleop.sideproc import main

sys.exit(main("slave"))
