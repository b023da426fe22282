"""The parallel lane batch: chunks claimed one by one by the caller and helper threads.

``Scenario.batch(parallel=True)`` runs here. Each thread takes the next chunk of
``dynamics.CHUNK`` lanes from a shared atomic counter and integrates it with the
same compiled ``_simulate_chunk`` as the serial kernel, so every lane is bit for
bit what ``simulate_lanes_serial`` computes, whichever thread ran it.

Why not numba's ``prange``: it hands each thread a fixed share up front, and
waits for all of them. On the 2-core VM this package is
measured on, a helper thread that slept (numba's OpenMP workers sleep a few ms
after each batch) is often woken 3-4 ms late; the caller then finishes its
share and waits, and the batch takes longer than a serial one (7 ms against
5.7 ms, 161 lanes). Here the caller goes on taking chunks while a helper is not
there yet, so a late helper costs at most its share of the speed-up, and
``prepare`` wakes the helpers ahead of a batch (the solver calls it before it
builds the Scenario), so that they wait spinning, for a bounded time, instead
of asleep.

Any nogil kernel can run on the pool (``LanePool.run_kernel``) if it takes
``(*args, order, sync, slot)`` and keeps the claim protocol of ``shared_lanes``:
``join`` first (return if it says no), ``claim`` positions of ``order`` until one
is past its end, then ``leave``. The look-ahead's per-candidate work unit
(``model/state_aware.py``) is the other such kernel.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from ground_height_corrector.model import dynamics as dyn

# Helper states, one int64 slot per helper and batch.
IDLE, JOINED, DONE, CLOSED = 0, 1, 2, 3
SPIN_SECONDS = 0.02       # [s] longest a prepared helper waits spinning for a batch


@intrinsic
def _atomic_add(typingctx, array, index, value):
    """Return array[index] and add ``value`` to it, atomically (sequentially consistent)."""
    sig = types.int64(array, types.intp, types.int64)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]])
        return builder.atomic_rmw('add', ptr, args[2], 'seq_cst')
    return sig, codegen


@intrinsic
def _atomic_cas(typingctx, array, index, expected, new):
    """Set array[index] to ``new`` if it is ``expected``; return the old value (atomic)."""
    sig = types.int64(array, types.intp, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]])
        pair = builder.cmpxchg(ptr, args[2], args[3], 'seq_cst', 'seq_cst')
        return builder.extract_value(pair, 0)
    return sig, codegen


@njit(**dyn.KERNEL)
def shared_lanes(tables, chunk_table, chunk_lo, chunk_hi, ground, changed, arm, n0, n1, dt,
                 prm, state, acc, offsets, order, sync, slot):
    """Integrate chunks ``order[c]`` for the c this thread claims; return how many.

    Chunk k covers lanes chunk_lo[k] .. chunk_hi[k] (at most CHUNK, all on one
    pattern, ``tables[chunk_table[k]]``), so a chunk shares one pattern row per
    sample and stays vectorised; lanes are independent, so each one is bit for bit
    what ``simulate_lanes_serial`` computes on its own table. One table for the grid
    of a curve (``LanePool.run``); one per swing-height candidate for the swing
    surface (``model/swing.py``).

    ``sync[0]`` is the next unclaimed position in ``order``; ``sync[s]`` (s >= 1) the
    state of helper s. The caller (slot 0) claims until none are left, then closes
    the slot of every helper that has not joined and waits for those that did, so
    that no helper touches ``state``/``acc`` after it returns. A helper (slot >= 1)
    joins only if its slot is still IDLE.
    """
    if not join(sync, slot):
        return 0
    no_trace = np.empty((0, dyn.N_TRACE))
    done = 0
    while True:
        c = claim(sync)
        if c >= order.size:
            break
        k = order[c]
        dyn._simulate_chunk(tables[chunk_table[k]], ground, changed, arm, n0, n1, dt, prm,
                            state, acc, offsets, chunk_lo[k], chunk_hi[k], no_trace)
        done += 1
    leave(sync, slot)
    return done


def block_chunks(tables, sizes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(chunk_table, chunk_lo, chunk_hi) of ``shared_lanes`` for consecutive lane blocks.

    Block b holds ``sizes[b]`` lanes on table ``tables[b]``, right after block b − 1;
    each block is cut into chunks of at most CHUNK lanes (a chunk never mixes tables).
    """
    chunk_table, chunk_lo, chunk_hi = [], [], []
    lo = 0
    for table, size in zip(tables, sizes):
        hi = lo + int(size)
        for c in range(lo, hi, dyn.CHUNK):
            chunk_table.append(table)
            chunk_lo.append(c)
            chunk_hi.append(min(c + dyn.CHUNK, hi))
        lo = hi
    return (np.asarray(chunk_table, dtype=np.int64), np.asarray(chunk_lo, dtype=np.int64),
            np.asarray(chunk_hi, dtype=np.int64))


@njit(**dyn.KERNEL)
def claim(sync):
    """Return the next unclaimed position of the batch's order (``sync[0]``), atomically."""
    return _atomic_add(sync, 0, 1)


@njit(**dyn.KERNEL)
def join(sync, slot):
    """Tell whether this thread takes part: the caller always, a helper if its slot is IDLE."""
    return slot == 0 or _atomic_cas(sync, slot, IDLE, JOINED) == IDLE


@njit(**dyn.KERNEL)
def leave(sync, slot):
    """End a thread's part: a helper marks DONE; the caller closes or waits for every helper.

    After this returns in the caller, no helper touches the lanes' state any more.
    """
    if slot > 0:
        _atomic_add(sync, slot, DONE - JOINED)
    else:
        for s in range(1, sync.size):
            if _atomic_cas(sync, s, IDLE, CLOSED) == JOINED:
                while _atomic_add(sync, s, 0) != DONE:
                    pass                       # a helper finishing its last chunk


@njit(**dyn.KERNEL)
def _spin_until(flag, value, iterations):
    """Spin until flag[0] >= value, at most ``iterations`` times; tell whether it came."""
    for _ in range(iterations):
        if _atomic_add(flag, 0, 0) >= value:
            return True
    return False


def chunk_order(n_lanes: int) -> np.ndarray:
    """Chunks from the middle of the grid outward: the long ones (no fall) first.

    Lanes near z̃ = 0 walk the whole horizon, those at the ends fall early, so
    this order lets the last chunks claimed be the short ones. The results do
    not depend on it.
    """
    n_chunks = (n_lanes + dyn.CHUNK - 1) // dyn.CHUNK
    centre = np.arange(n_chunks) * dyn.CHUNK + 0.5 * (dyn.CHUNK - 1) - 0.5 * (n_lanes - 1)
    return np.argsort(np.abs(centre), kind='stable').astype(np.int64)


class LanePool:
    """The caller of ``run`` plus helper threads (started on demand, daemons)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._run_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._job = None
        self._serial = 0                              # batches posted so far
        self._posted = np.zeros(1, dtype=np.int64)    # the same, read by spinning helpers
        self._wake = 0                                # wake-ups sent by prepare() so far
        self._last_wake = (-1, 0.0)                   # (batch serial, time) of the last one
        self._spin_iterations = 0

    def _ensure(self, helpers: int) -> None:
        while len(self._threads) < helpers:
            thread = threading.Thread(target=self._helper_main, args=(len(self._threads) + 1,),
                                      name='ghc-lanes', daemon=True)
            self._threads.append(thread)
            thread.start()

    def prepare(self, n_threads: int) -> None:
        """Wake the helpers of an ``n_threads`` batch that is coming soon (cheap).

        A second call while the helpers still spin for the same batch sends no
        second wake-up, which would leave them spinning for nothing after it.
        """
        if n_threads < 2:
            return
        with self._cond:
            self._ensure(n_threads - 1)
            now = time.monotonic()
            serial, at = self._last_wake
            if serial == self._serial and now - at < SPIN_SECONDS:
                return
            self._last_wake = (self._serial, now)
            self._posted[0] = self._serial        # undo a release(): spin for the next batch
            self._wake += 1
            self._cond.notify_all()

    def release(self) -> None:
        """Send helpers that ``prepare`` woke back to sleep: no batch follows (cheap).

        A spinning helper sees the posted count jump past its batch, finds no job and
        sleeps again, instead of spinning on a core for up to SPIN_SECONDS (the
        look-ahead's risk gate found a calm state). The next ``prepare`` or batch
        resets the count.
        """
        with self._cond:
            self._last_wake = (-1, 0.0)
            self._posted[0] = np.iinfo(np.int64).max

    def _calibrate(self) -> int:
        iterations = 200_000
        start = time.perf_counter()
        _spin_until(np.zeros(1, dtype=np.int64), 1, iterations)
        seconds = max(time.perf_counter() - start, 1e-6)
        return max(1, int(SPIN_SECONDS * iterations / seconds))

    def _helper_main(self, slot: int) -> None:
        self._spin_iterations = self._spin_iterations or self._calibrate()
        seen_job, seen_wake = 0, 0
        while True:
            with self._cond:
                while self._serial == seen_job and self._wake == seen_wake:
                    self._cond.wait()
                seen_wake = self._wake
                waiting = self._serial == seen_job
                target = seen_job + 1
            if waiting:        # prepared: wait spinning (no GIL) for the batch
                _spin_until(self._posted, target, self._spin_iterations)
            with self._cond:
                if self._serial == seen_job:
                    continue                   # nothing came: sleep again
                seen_job, job = self._serial, self._job
            if job is not None and slot < job[1][-1].size:
                job[0](*job[1], slot)

    def run(self, args: tuple, n_threads: int) -> None:
        """Integrate every lane of ``args`` (simulate_lanes_serial's arguments)."""
        table, rest, lanes = args[0], args[1:], args[-1].size
        lo = np.arange(0, lanes, dyn.CHUNK, dtype=np.int64)
        hi = np.minimum(lo + dyn.CHUNK, lanes)
        self._run(shared_lanes, (table[np.newaxis], np.zeros(lo.size, dtype=np.int64), lo, hi,
                                 *rest), chunk_order(lanes), n_threads)

    def run_tables(self, args: tuple, order: np.ndarray, n_threads: int) -> None:
        """Integrate the chunks of ``args`` (shared_lanes' arguments) in ``order``."""
        self._run(shared_lanes, args, order, n_threads)

    def run_kernel(self, kernel, args: tuple, order: np.ndarray, n_threads: int) -> None:
        """Run ``kernel(*args, order, sync, slot)`` (the claim protocol) on the pool."""
        self._run(kernel, args, order, n_threads)

    def _run(self, kernel, args: tuple, order: np.ndarray, n_threads: int) -> None:
        with self._run_lock:                   # one batch at a time
            helpers = max(0, min(n_threads, order.size) - 1)
            sync = np.zeros(1 + helpers, dtype=np.int64)
            job = (kernel, (*args, order, sync))
            if helpers:
                with self._cond:
                    self._ensure(helpers)
                    self._job = job
                    self._serial += 1
                    self._posted[0] = self._serial
                    self._cond.notify_all()
            kernel(*job[1], 0)
            if helpers:
                with self._cond:
                    if self._job is job:
                        self._job = None       # let go of the arrays


_POOL: tuple[int, LanePool] | None = None
_POOL_LOCK = threading.Lock()


def pool() -> LanePool:
    """Return the lane pool of this process; a fork gets a new one (threads do not survive it)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None or _POOL[0] != os.getpid():
            _POOL = (os.getpid(), LanePool())
        return _POOL[1]
