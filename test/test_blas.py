# Copyright 2026 The dcmotor_ros authors.
# Licensed under the Apache License, Version 2.0.
"""One BLAS thread in the package's processes, unless the user chose a count."""

import json
import os
import subprocess
import sys

from dcmotor_ros.blas import THREAD_VARIABLES

#: Limit, then load scipy's own BLAS (after the limit), and say every BLAS's thread count.
PROBE = '''
import json, sys
import numpy
from dcmotor_ros.blas import limit_blas_threads
applied = limit_blas_threads()
import scipy.linalg
from threadpoolctl import threadpool_info
print(json.dumps({'applied': applied, 'threads': [
    i['num_threads'] for i in threadpool_info() if i['user_api'] == 'blas']}))
'''


def probe(**env) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    out = subprocess.run([sys.executable, '-c', PROBE], env={**clean, **env},
                         capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout)


def test_every_blas_runs_one_thread_loaded_before_or_after_the_limit():
    got = probe()
    # numpy's and scipy's own OpenBLAS, both limited (the probe sees other counts: below).
    assert got['applied'] and len(got['threads']) >= 2 and set(got['threads']) == {1}, got


def test_a_thread_count_the_user_set_is_kept():
    got = probe(OPENBLAS_NUM_THREADS='2')
    assert not got['applied'] and set(got['threads']) == {2}, got
