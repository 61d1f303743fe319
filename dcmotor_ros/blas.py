# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""
One BLAS thread per process for the package's own commands and the tuner node.

Their linear algebra is small: 8 x 8 matrix exponentials of the plant's discretization, solves
and SVDs of least-squares steps with a few columns.  OpenBLAS's worker threads (numpy and scipy
each bring a copy) gain nothing there and spin between calls, taking the cores from the rig's
nodes and from each other: on a busy 2-core machine an identification takes more than twice
as long with the default threads as with one (docs/benchmarks.md).  A user who sets the thread
count (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``) keeps it.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

__all__ = ['THREAD_VARIABLES', 'limit_blas_threads']

#: The variables that set BLAS thread counts: one of them set means the user chose.
THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def limit_blas_threads(threads: int = 1) -> bool:
    """
    Run BLAS with ``threads`` threads in this process and the processes it starts.

    The BLAS libraries loaded already are limited now (threadpoolctl); those loaded later, in
    this process or a child, read ``OPENBLAS_NUM_THREADS`` and ``OMP_NUM_THREADS``.  Nothing is
    changed when one of :data:`THREAD_VARIABLES` is set.  Return whether the limit was applied.
    """
    if any(name in os.environ for name in THREAD_VARIABLES):
        return False
    for name in THREAD_VARIABLES[:2]:
        os.environ[name] = str(threads)
    threadpool_limits(limits=threads, user_api='blas')
    return True
