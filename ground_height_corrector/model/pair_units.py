"""The look-ahead's batch as work units of the lane pool: shared tables, own swing rows.

The look-ahead walks pairs (δ, h): the next foothold planned at μ + δ, the swing onto
it at apex h. A pair's pattern table is the plan's (``pattern.plan_rows`` of the
planned heights, or the flat table for a level plan) with the rows of that one swing
(``pattern.swing_rows``) sampled again at h. All pairs of one δ share every other
row, so the batch fills one table per δ (a *table unit*) and, per pair at a raised
apex, only its swing rows (in a buffer of its own, with the few neighbouring rows a
sample reads copied from its δ's table). A *pair unit* then runs the pair's
single-lane prefix from the state and its lanes from the prefix, each in up to three
segments: on the δ table before and after the samples that read a swing row, on the
pair's own rows between them. After those samples every pair of one δ reads the same
table, so a *tail unit* runs all their lanes on from there together, in full chunks
of CHUNK lanes (20 lanes of four apexes: a chunk of 16 and one of 4, instead of four
chunks of 5 each padded to 8).

Bit for bit: every row a run reads holds the value the pair's full table holds
(the same ``plan_rows`` arithmetic on the same heights and apex, or a copy of it),
and a run cut into segments is the run in one piece (``_simulate_chunk`` keeps all
of a lane's state in ``state``/``acc``; a lane that fell is left untouched, so a
segment after every lane fell changes nothing). Tested against one ``cost`` run per
pair and against stored answers.

Order and hand-off: the D table units come first in the claim order, then the prefix
groups, so a unit is claimed only once what it needs is being made; it waits
(spinning, no GIL) for that, at most one table fill or prefix group. A tail is not a
unit: the thread that finishes the last pair of its δ runs it, so nobody waits for
it (tail units waited 0.6 ms per answer on the busy machine for pairs that the other
thread held when the OS took its core). The claim protocol is
``lanes.shared_lanes``'.
"""

from __future__ import annotations

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import lanes
from ground_height_corrector.model.packed_prefix import run_group
from ground_height_corrector.model.pattern import plan_rows


def raised_samples(swing_lo: int, swing_hi: int, n0: int, end: int) -> tuple[int, int]:
    """Return the samples [a, b) of a run from n0 to end that read a row in [swing_lo, swing_hi).

    Sample n reads the half-sample rows 2n, 2n + 1 and 2n + 2 (RK4's start, middle and
    end), so it reads one of them iff 2n + 2 >= swing_lo and 2n < swing_hi. Empty
    (b <= a) when the swing rows are empty or outside the run.
    """
    if swing_hi <= swing_lo:
        return n0, n0
    a = max((swing_lo - 1) // 2, n0)
    b = min((swing_hi + 1) // 2, end)
    return (a, b) if b > a else (n0, n0)


@numba.njit(**dyn.KERNEL)
def _segments(table, own, a, b, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets,
              lo, hi, no_trace):
    """Lanes lo..hi from n0 to n1: on ``own`` for the samples [a, b), else on ``table``."""
    m1 = min(max(a, n0), n1)
    m2 = min(max(b, m1), n1)
    if m1 > n0:
        dyn._simulate_chunk(table, ground, changed, arm, n0, m1, dt, prm, state, acc, offsets,
                            lo, hi, no_trace)
    if m2 > m1:
        dyn._simulate_chunk(own, ground, changed, arm, m1, m2, dt, prm, state, acc, offsets,
                            lo, hi, no_trace)
    if n1 > m2:
        dyn._simulate_chunk(table, ground, changed, arm, m2, n1, dt, prm, state, acc, offsets,
                            lo, hi, no_trace)


@numba.njit(**dyn.KERNEL)
def _chunks(table, own, a, b, ground, changed, arm, n0, n1, dt, prm, state, acc, offsets, lo,
            hi, no_trace):
    """Lanes lo..hi from n0 to n1 in chunks of CHUNK lanes (``_segments`` each)."""
    for chunk in range(lo, hi, dyn.CHUNK):
        _segments(table, own, a, b, ground, changed, arm, n0, n1, dt, prm, state, acc,
                  offsets, chunk, min(chunk + dyn.CHUNK, hi), no_trace)


@numba.njit(**dyn.KERNEL)
def _wait(flags, index, value):
    """Spin (no GIL) until flags[index] >= value: another thread is finishing that work."""
    while lanes._atomic_add(flags, index, 0) < value:
        pass


@numba.njit(**dyn.KERNEL)
def pair_units(tables, own_tables, flat_table, flat, heights, grounds, row_lo, row_hi, body,
               body_k, feet, foot_j, swinging, gait, pair_delta, pair_own, gaits, swing_lo,
               swing_hi, raised_a, raised_b, tail_from, group_lo, group_hi, group_size, ready,
               pairs_done, prefix_state, prefix_acc, prefixes_done, changed, arm_prefix,
               arm_batch, n0, split, end, dt, prm, start, start_acc, offsets, state, acc,
               n_nodes, order, sync, slot):
    """Run the units ``order[u]`` this thread claims: tables, prefix groups, then pairs.

    Unit d < D (D = ``flat.size``): δ d's table, rows row_lo … row_hi − 1 of
    ``tables[d]`` (``plan_rows`` of ``heights[d]`` with the nominal ``gait``; nothing
    for a level plan, which reads ``flat_table``), then ``ready[d]`` is set. Unit D + g
    (g < G = ``prefixes_done.size``): the pairs g·VECTOR_LANES … of prefix group g:
    for each with ``pair_own[i]`` >= 0 its swing rows swing_lo … swing_hi − 1 again
    with ``gaits[i]`` in ``own_tables[pair_own[i]]`` and the rows its samples raised_a …
    raised_b − 1 also read copied from the δ table; then their prefixes from ``start``
    (n0 to split) side by side (``packed_prefix.run_group``) into columns i of
    ``prefix_state``/``prefix_acc``, and ``prefixes_done[g]`` is set. Unit D + G + i:
    pair i on δ ``pair_delta[i]``: lanes i·n_nodes … (i + 1)·n_nodes − 1 of
    ``state``/``acc`` from its prefix's end to ``end``, in chunks — only to
    ``tail_from`` if its δ has a tail (``group_size[d]`` > 1), then ``pairs_done[d]``
    counts it; the last of the ``group_size[d]`` pairs counted runs δ d's tail: lanes
    group_lo[d] … group_hi[d] − 1 (its pairs' lanes, adjacent) from ``tail_from`` to
    ``end`` on the δ table, which every pair of δ reads there, in chunks of CHUNK lanes
    across its pairs instead of one padded chunk per pair.
    """
    if not lanes.join(sync, slot):
        return 0
    no_trace = np.empty((0, dyn.N_TRACE))
    n_tables = flat.size
    n_groups = prefixes_done.size
    n_pairs = pair_delta.size
    done = 0
    while True:
        u = lanes.claim(sync)
        if u >= order.size:
            break
        unit = order[u]
        done += 1
        if unit < n_tables:
            if not flat[unit]:
                plan_rows(tables[unit], row_lo, row_hi, body, body_k, feet, foot_j, swinging,
                          heights[unit], gait)
            lanes._atomic_add(ready, unit, 1)
            continue
        if unit < n_tables + n_groups:
            g = unit - n_tables
            first = g * dyn.VECTOR_LANES
            last = min(first + dyn.VECTOR_LANES, n_pairs)
            for i in range(first, last):
                d = pair_delta[i]
                _wait(ready, d, 1)
                if pair_own[i] >= 0:
                    table = flat_table if flat[d] else tables[d]
                    own = own_tables[pair_own[i]]
                    for r in range(2 * raised_a, swing_lo):
                        own[r] = table[r]
                    for r in range(swing_hi, 2 * raised_b + 1):
                        own[r] = table[r]
                    plan_rows(own, swing_lo, swing_hi, body, body_k, feet, foot_j, swinging,
                              heights[d], gaits[i])
            run_group(tables, own_tables, flat_table, flat, grounds, pair_delta, pair_own,
                      raised_a, raised_b, first, last, changed, arm_prefix, n0, split, dt, prm,
                      start, start_acc, prefix_state, prefix_acc)
            lanes._atomic_add(prefixes_done, g, 1)
            continue
        i = unit - n_tables - n_groups
        d = pair_delta[i]
        _wait(prefixes_done, i // dyn.VECTOR_LANES, 1)
        table = flat_table if flat[d] else tables[d]
        own = table
        a, b = n0, n0
        if pair_own[i] >= 0:
            own = own_tables[pair_own[i]]
            a, b = raised_a, raised_b
        lo, hi = i * n_nodes, (i + 1) * n_nodes
        for j in range(lo, hi):
            for r in range(4):
                state[r, j] = prefix_state[r, i]
            for r in range(dyn.N_ACC):
                acc[r, j] = prefix_acc[r, i]
        stop = tail_from if group_size[d] > 1 else end
        if stop > split:
            _chunks(table, own, a, b, grounds[d], changed, arm_batch, split, stop, dt, prm,
                    state, acc, offsets, lo, hi, no_trace)
        if lanes._atomic_add(pairs_done, d, 1) == group_size[d] - 1 and group_size[d] > 1:
            # The last of δ's pairs to get here runs their tail: nobody waits for it.
            _chunks(table, table, n0, n0, grounds[d], changed, arm_batch, tail_from, end, dt,
                    prm, state, acc, offsets, group_lo[d], group_hi[d], no_trace)
    lanes.leave(sync, slot)
    return done
