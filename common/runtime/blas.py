"""One BLAS thread per process: imported before numpy by every process and command.

The core calls BLAS only while it builds a controller (Lyapunov, ZOH) and for the
transparency estimate's projections (one output a row, the same bits with any thread
count); the metrics' long sums are compiled loops (``common.sim.metrics.weighted_sum``),
since BLAS's dot splits those among its threads. OpenBLAS's idle threads spin on a core
after each call, which on a 2-core machine takes a core from a sweep worker or from a
real-time loop. A variable the user has set is kept.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
