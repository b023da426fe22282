"""Item 5: cold start, import + JIT with an empty and with a warm numba cache."""

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from ground_height_corrector.bench.common import log


_START_SCRIPT = r'''
import json, time
t0 = time.perf_counter()
from ground_height_corrector.model.params import load_config
from ground_height_corrector.solver import Solver
t1 = time.perf_counter()
solver = Solver(load_config())
solver.warm_up()
t2 = time.perf_counter()
solver.solve(0.0, 0.01)
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "jit": t2 - t1, "first_solve": t3 - t2}))
'''


def _start_once(cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    start = time.perf_counter()
    result = subprocess.run([sys.executable, '-c', _START_SCRIPT], env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, timeout=900)
    wall = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f'start-up subprocess failed: {result.stderr[-2000:]}')
    out = json.loads(result.stdout.strip().splitlines()[-1])
    out['process'] = wall
    return out


def bench_cold_start(config, opts) -> dict:
    """Item 5: fresh interpreter, import + warm-up with an empty and a warm numba cache."""
    cold, warm = [], []
    for i in range(opts.cold_reps):
        with tempfile.TemporaryDirectory(prefix='ghc-numba-cache-') as cache_dir:
            log(f'  cold start {i + 1}/{opts.cold_reps} (empty numba cache, about a minute)')
            cold.append(_start_once(cache_dir))
            for _ in range(opts.warm_reps if i == 0 else 0):
                warm.append(_start_once(cache_dir))

    def agg(runs):
        return {key: float(np.median([r[key] for r in runs])) for key in runs[0]} if runs else {}
    return {'cold': agg(cold), 'warm': agg(warm), 'cold_n': len(cold), 'warm_n': len(warm)}
