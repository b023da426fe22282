"""Single-lane prefixes of different pattern tables, packed as the lanes of one chunk.

Every (δ, h) pair of the look-ahead runs one lane from the robot's state up to the
first changed-plate sample (its prefix) on a table of its own. One lane alone costs
about what VECTOR_LANES lanes cost together (dynamics: the vectorised lane loop), so
``run_group`` integrates up to VECTOR_LANES prefixes side by side, each lane on its
own table: before every sample it copies each lane's three pattern rows (RK4's start,
middle and end) and its ground into a row buffer, lane by lane, and the lane loop
reads them from there instead of one row shared by the chunk.

Bit for bit: the step is ``dynamics._lanes_step``'s — the same ``rk4_step`` and
``record`` on the same values, vector and scalar iterations being the same IEEE
operations — so every lane is the single-lane prefix on its own table (tested
through the look-ahead's answers). The quantities ``_lanes_step`` leaves in the
chunk buffer for traces are not kept: a prefix is never traced.
"""

from __future__ import annotations

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model.dynamics import CHUNK
from ground_height_corrector.model.pattern import N_COLUMNS

# Row buffer rows per lane: rows 2n, 2n + 1, 2n + 2 of its table, then its two grounds.
R_GROUND = 3 * N_COLUMNS
R_ROWS = R_GROUND + 2


@numba.njit(**dyn.INLINE)
def _row(rb, base, j):
    """Pattern row ``base`` … base + 17 of lane j in the row buffer, as a tuple."""
    b = base * CHUNK + j
    return (rb[b], rb[b + CHUNK], rb[b + 2 * CHUNK], rb[b + 3 * CHUNK], rb[b + 4 * CHUNK],
            rb[b + 5 * CHUNK], rb[b + 6 * CHUNK], rb[b + 7 * CHUNK], rb[b + 8 * CHUNK],
            rb[b + 9 * CHUNK], rb[b + 10 * CHUNK], rb[b + 11 * CHUNK], rb[b + 12 * CHUNK],
            rb[b + 13 * CHUNK], rb[b + 14 * CHUNK], rb[b + 15 * CHUNK], rb[b + 16 * CHUNK],
            rb[b + 17 * CHUNK])


@numba.njit(**dyn.INLINE)
def _lanes_step_rows(buf, rb, width, t, dt, c0, c1, arm0, arm1, p):
    """``dynamics._lanes_step`` with each lane's pattern rows and ground from ``rb``."""
    alive = 0
    for j in range(width):   # the vectorised loop: only buf and rb are touched
        z = buf[dyn.B_Z * CHUNK + j]
        zd = buf[dyn.B_ZD * CHUNK + j]
        ph = buf[dyn.B_PHI * CHUNK + j]
        phd = buf[dyn.B_PHID * CHUNK + j]
        off = buf[dyn.B_OFFSET * CHUNK + j]
        g0 = rb[R_GROUND * CHUNK + j] + c0 * off
        g1 = rb[(R_GROUND + 1) * CHUNK + j] + c1 * off
        zn, zdn, phn, phdn, k1 = dyn.rk4_step(z, zd, ph, phd, _row(rb, 0, j),
                                              _row(rb, N_COLUMNS, j),
                                              _row(rb, 2 * N_COLUMNS, j), g0, g1, dt, p)
        keep = dyn.record(buf, j, t, dt, z, zd, ph, phd, k1, arm0, arm1, p)
        buf[dyn.B_Z * CHUNK + j] = zn if keep else z
        buf[dyn.B_ZD * CHUNK + j] = zdn if keep else zd
        buf[dyn.B_PHI * CHUNK + j] = phn if keep else ph
        buf[dyn.B_PHID * CHUNK + j] = phdn if keep else phd
        alive += 1 if keep else 0
    return alive


@numba.njit(**dyn.KERNEL)
def run_group(tables, own_tables, flat_table, flat, grounds, pair_delta, pair_own, raised_a,
              raised_b, first, last, changed, arm, n0, split, dt, prm, start, start_acc,
              out_state, out_acc):
    """Prefixes of pairs first … last − 1 (at most CHUNK) from ``start``, n0 to split.

    Pair i reads the table of its δ (``flat_table`` for a level plan), or its own
    (``own_tables[pair_own[i]]``) at the samples raised_a … raised_b − 1 if it has one,
    and the ground ``grounds[pair_delta[i]]``; offsets are 0 (no lane has reached
    the changed plate). Results go to column i of ``out_state`` (4, P) and
    ``out_acc`` (N_ACC, P).
    """
    lanes = last - first
    width = dyn.padded_width(lanes)
    buf = np.empty(dyn.B_ROWS * CHUNK)
    rb = np.empty(R_ROWS * CHUNK)
    for j in range(width):               # padding lanes: copies of the last pair
        for r in range(4):
            buf[r * CHUNK + j] = start[r]  # B_Z, B_ZD, B_PHI, B_PHID are rows 0 … 3
        buf[dyn.B_OFFSET * CHUNK + j] = 0.0
        for r in range(dyn.N_ACC):
            buf[(dyn.B_ACC + r) * CHUNK + j] = start_acc[r]
    p = dyn.param_tuple(prm)
    for n in range(n0, split):
        own_now = raised_a <= n < raised_b
        for j in range(width):
            i = first + min(j, lanes - 1)
            d = pair_delta[i]
            src = flat_table if flat[d] else tables[d]
            if own_now and pair_own[i] >= 0:
                src = own_tables[pair_own[i]]
            for k in range(3):
                row = src[2 * n + k]
                for col in range(N_COLUMNS):
                    rb[(k * N_COLUMNS + col) * CHUNK + j] = row[col]
            rb[R_GROUND * CHUNK + j] = grounds[d, n, 0]
            rb[(R_GROUND + 1) * CHUNK + j] = grounds[d, n, 1]
        c0 = changed[n, 0]
        c1 = changed[n, 1]
        alive = _lanes_step_rows(buf, rb, width, n * dt, dt, c0, c1, arm[n, 0] * c0 > 0.0,
                                 arm[n, 1] * c1 > 0.0, p)
        if alive == 0:
            break
    for j in range(lanes):
        for r in range(4):
            out_state[r, first + j] = buf[r * CHUNK + j]
        for r in range(dyn.N_ACC):
            out_acc[r, first + j] = buf[(dyn.B_ACC + r) * CHUNK + j]
