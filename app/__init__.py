"""Bridge structural-health monitoring: the service (API, worker, dashboard) and its analysis.

Importing the package caps the BLAS libraries' own thread pools at one thread, unless the
environment already says otherwise (``OPENBLAS_NUM_THREADS`` and its kin, read once when numpy or
scipy loads its BLAS, so it has to happen here, before either is imported). The service runs
its parallel work as processes, one a core (API replicas, ``shm worker`` processes); a BLAS
pool of its own in each of them spins threads on the cores the other processes need, and its
products here are small (15 x 15 Gram matrices, 100-sample fits). Measured by
``bench/bench_f1.py``: the worker's analysis of a stored passage took 1.9 ms with the default
pool against 1.2 ms with one thread on a 2-core machine at load 4-6, and 1.49 against 1.25 ms
of the timed thread's CPU at load 0.7. The Dockerfile sets the same.
"""

import os as _os

for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_variable, "1")
