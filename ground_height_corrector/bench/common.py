"""What the benchmark items share: settings, tolerances, timing and agreement checks."""

import math
import sys
import time

import numpy as np

from ground_height_corrector.model.params import WALKING_FIELDS

SIGMA = 0.01                 # [m] perceived σ of every benchmarked estimate (l = 6σ = 0.06 m)
SINGLE_RUN_OFFSET = 0.01     # [m] z̃ of the single-run comparison (an EC that does not fall)
GRIDS = (41, 81, 161, 321)
HORIZONS = (3.2, 4.8, 7.2, 9.6)
ITEMS = ('1', '2', '3', '4', '5', '6', '7', '8', '9', '10')
# Items also selected by name (``--only``).
ITEM_NAMES = {'look_ahead': '9', 'markers': '10'}
# Tolerances of the agreement checks (what "the same outputs" means here).
TOL_ROUND_OFF = 1e-12        # [m, rad] kernel vs NumPy reference, same RK4 on the same samples
TOL_CONTINUOUS = 5e-5        # [m, rad] fixed 1.5 ms RK4 vs solve_ivp on the continuous pattern
TOL_INDICATOR_REL = 1e-9     # relative, raw indicators and K of a batch vs another
TOL_INDICATOR_ABS = 1e-12    # absolute floor of the same check (SI units)
TARGETS = {
    'full_solve_ms': 10.0, 'cached_ms': 1.0, 'e2e_p99_fraction': 0.02,
    'vs_solve_ivp': 100.0, 'vs_numpy_batch': 20.0,
    'new_gait_ms': 4.0, 'new_gait_vs_reference': 0.25,
    'varying_table_p99_ms': 5.0, 'varying_table_cpu_ms': 2.0,
}


def log(message: str) -> None:
    """Print a progress line to stderr."""
    print(f'[bench {time.strftime("%H:%M:%S")}] {message}', file=sys.stderr, flush=True)


def summary(seconds) -> dict:
    """n, median, p99, min and max of durations given in seconds, in milliseconds."""
    ms = 1e3 * np.asarray(seconds, dtype=float)
    if ms.size == 0:
        return {'n': 0, 'median': math.nan, 'p99': math.nan, 'min': math.nan, 'max': math.nan}
    return {'n': int(ms.size), 'median': float(np.median(ms)),
            'p99': float(np.percentile(ms, 99)), 'min': float(ms.min()),
            'max': float(ms.max())}


def timed(fn, *args, **kwargs):
    """(seconds, result) of one call."""
    start = time.perf_counter()
    out = fn(*args, **kwargs)
    return time.perf_counter() - start, out


def walking_set(i: int, base) -> dict:
    """Return the i-th walking-parameter set of a sequence that never repeats.

    Step lengths 0.30 .. 0.40 m (golden-ratio sequence), the other fields as
    configured: what a walking controller adapting the step length every step sends.
    """
    frac = (i * 0.6180339887498949) % 1.0
    values = {name: float(getattr(base, name)) for name in WALKING_FIELDS}
    values['step_length'] = round(0.30 + 0.10 * frac, 9)
    return values


def agreement(a: dict, b: dict, names=None) -> dict:
    """Compare two raw-indicator dicts: equal fall pattern and max differences.

    Returns {'max_abs', 'max_rel', 'same_falls', 'ok'}; ``ok`` applies
    |a − b| <= TOL_INDICATOR_REL |a| + TOL_INDICATOR_ABS to every finite entry.
    """
    names = list(a) if names is None else names
    max_abs = max_rel = 0.0
    ok = True
    same = bool(np.array_equal(a['fell'], b['fell'])
                and np.array_equal(a['fall_reason'], b['fall_reason']))
    for name in names:
        x, y = np.asarray(a[name], float), np.asarray(b[name], float)
        finite = np.isfinite(x)
        if not np.array_equal(finite, np.isfinite(y)):
            ok = False
            continue
        diff = np.abs(x[finite] - y[finite])
        if diff.size:
            max_abs = max(max_abs, float(diff.max()))
            scale = np.abs(x[finite])
            max_rel = max(max_rel, float(np.max(diff / np.maximum(scale, 1e-300))))
            ok &= bool(np.all(diff <= TOL_INDICATOR_REL * scale + TOL_INDICATOR_ABS))
    return {'max_abs': max_abs, 'max_rel': max_rel, 'same_falls': same, 'ok': bool(ok and same)}
