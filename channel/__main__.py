"""``python -m channel``: the delaying network between master and slave."""

import sys

from channel.process import main

sys.exit(main())
