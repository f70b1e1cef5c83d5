"""The testbed's tools: the ``teleop`` command and what its subcommands run.

``teleop.cli`` is the entry point; ``teleop.live`` starts and supervises the three
processes (``teleop run``), ``teleop.soak`` plays and judges soak profiles,
``teleop.offline`` runs the offline simulator (``sim``, ``sweep``, ``compare``),
``teleop.report`` turns results into one HTML page, ``teleop.bench`` measures.
Importing this package keeps BLAS to one thread (``common.runtime.blas``), before numpy.
"""

import common.runtime.blas  # noqa: F401
