"""K(z̃; h): the ground-change experiment with the swing onto the changed foothold at height h.

The planner chooses two things per footstep: the height ẑ it expects the next
foothold at (eq. 5) and how high the foot swings on the way there. Both act on
the same error z̃ = z_real − ẑ: the foot passes the plate edge at its apex, so a
plate more than about h above the plan stubs the toe (the EC fall cliff moves
with h), while a lower plate is never touched during the swing.

``SwingSurface`` simulates K for candidate swing heights in one batch: the
Scenario's gait everywhere, except that the swing onto foothold
``change_footstep`` (the one whose height is uncertain) has apex h; every other
step keeps ``walking.swing_height`` h₀. Only that swing differs, so every
candidate shares the flat walk up to its lift-off; from there each candidate's
single lane walks to the plate switch (mid swing), and then all candidates' z̃
lanes integrate together (``lanes.shared_lanes``: one pattern per chunk).

Which z̃ a candidate h ≠ h₀ simulates: only z̃ >= 0. Derivation: with z̃ < 0
the changed plate is below the planned touchdown height, and the swing foot's
trajectory z_f(t) = h B(q) >= 0 (flat plan) stays at or above the plan during
the whole swing, so the foot meets no ground before its planned touchdown for
any h; after touchdown (q = 1) the trajectories of all h are identical (B and
its derivatives vanish there). The only effect of h on such a run is inertial:
the 5 kg foot's different vertical motion during the swing, which reaches φ
through the mass-weighted sums of the pattern. Measured (``test_swing.py``,
every z̃ < 0 simulated for h = 4, 5, 6 cm against 3 cm): |K(z̃; h) − K(z̃; h₀)| < 0.01
(2 mrad of max|φ|; about 0.002 typically, 0.008 right next to the LC cliff), and no
fall appears or vanishes. So for z̃ < 0 a candidate reuses the nominal K: the same
answer up to that inertial term, for about half the lanes. For z̃ >= 0 (early
contact) h decides whether the toe catches the plate edge, so those are simulated.

K of every candidate is formed against the nominal ideal-contact reference run
(the indicators that use one compare with the gait as walked normally).
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import lanes
from ground_height_corrector.model.params import GRAVITY
from ground_height_corrector.model.pattern import PlanSampler, swing_rows


class SwingTables:
    """The Scenario's pattern table with the swing onto ``change_footstep`` at candidate apexes.

    Rows outside that swing are the Scenario's own, bit for bit; the rows inside it
    are sampled again with the candidate apex (body and stance foot do not depend on
    h). Their clock-dependent part is computed once (``pattern.PlanSampler`` over just
    these rows) and each candidate is one pass of the fused row kernel: a candidate
    costs about 0.05 ms instead of the array version's 0.9 ms (the naive reference in
    test_swing.py, equal to rounding).
    """

    def __init__(self, scenario):
        self.scenario = scenario
        pattern = scenario.pattern
        gait = pattern.gait
        self.first, stop = swing_rows(gait, scenario.dt, scenario.change_footstep,
                                      pattern.table.shape[0])
        self.last = stop - 1
        r = scenario.config.robot
        self._sampler = PlanSampler(gait, scenario.dt, self.last + 1 - self.first,
                                    np.array([r.body_mass, r.foot_mass, r.foot_mass]),
                                    r.body_pitch_inertia, GRAVITY, first=self.first)

    def table(self, height: float) -> np.ndarray:
        """Return the pattern table with that swing's apex at ``height`` [m]."""
        table = np.empty_like(self.scenario.pattern.table)
        self.fill(table, height)
        return table

    def fill(self, out: np.ndarray, height: float) -> None:
        """Write the table with that swing's apex at ``height`` [m] to ``out`` (C order)."""
        out[...] = self.scenario.pattern.table
        # Rows first … last of ``out`` are a C-contiguous block: filled in place.
        self._sampler.fill(out[self.first:self.last + 1], self.scenario.pattern.planned,
                           swing_height=height)


def swing_table(scenario, height: float) -> np.ndarray:
    """Return the pattern table with the swing onto ``change_footstep`` at ``height`` [m]."""
    return SwingTables(scenario).table(height)


@dataclasses.dataclass(frozen=True)
class Surface:
    """K(z̃; h) on one z̃ grid for candidate swing heights (row i: heights[i])."""

    heights: np.ndarray          # candidate apex heights [m], ascending
    nominal: int                 # row of walking.swing_height
    z: np.ndarray                # z̃ grid [m]
    k: np.ndarray                # (len(heights), len(z)) K
    fell: np.ndarray             # (len(heights), len(z)) fall mask
    reason: np.ndarray           # (len(heights), len(z)) fall reason codes
    simulated: int               # lanes simulated for this surface
    # prepare_curve() per (row, objective), made on first use by the solver.
    prepared: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)


class SwingSurface:
    """Candidate tables and prefixes of one Scenario (cached: built once per gait)."""

    def __init__(self, scenario, heights):
        self.scenario = scenario
        nominal = scenario.gait.swing_height
        heights = np.unique(np.append(np.asarray(heights, dtype=float), nominal))
        self.heights = heights
        self.nominal = int(np.nonzero(heights == nominal)[0][0])
        sc = scenario
        lift_off = (sc.change_footstep - 1) * sc.samples_per_step
        if lift_off >= sc.split:
            raise ValueError('the swing onto the changed foothold must start before the switch')
        # The flat walk up to lift-off, shared by every candidate (one lane).
        state = sc.initial_state.reshape(4, 1).copy()
        acc = dyn.new_accumulators(1)
        dyn.simulate_lanes_serial(sc.pattern.table, sc.ground, sc.changed, sc.arm, 0, lift_off,
                                  sc.dt, sc.prm, state, acc, np.zeros(1))
        states, accs = [], []
        swing_tables = SwingTables(sc)
        # Every candidate's table written once, straight into the batch's stacked array.
        self.tables = np.empty((heights.size,) + sc.pattern.table.shape)
        for i, h in enumerate(heights):
            if i == self.nominal:
                self.tables[i] = sc.pattern.table
                states.append(sc.prefix_state)
                accs.append(sc.prefix_acc)
                continue
            swing_tables.fill(self.tables[i], h)
            s, a = state.copy(), acc.copy()
            dyn.simulate_lanes_serial(self.tables[i], sc.ground, sc.changed, sc.arm, lift_off,
                                      sc.split, sc.dt, sc.prm, s, a, np.zeros(1))
            states.append(s[:, 0].copy())
            accs.append(a[:, 0].copy())
        self.prefix_states = np.stack(states)
        self.prefix_accs = np.stack(accs)

    def raw(self, blocks, parallel: bool = True, n_threads: int | None = None):
        """Raw indicators of each (candidate row, offsets) block, all in one batch."""
        sc = self.scenario
        offsets = np.ascontiguousarray(np.concatenate([b[1] for b in blocks]), dtype=np.float64)
        state = np.empty((4, offsets.size))
        acc = np.empty((dyn.N_ACC, offsets.size))
        lo = 0
        for row, z in blocks:
            state[:, lo:lo + len(z)] = self.prefix_states[row][:, None]
            acc[:, lo:lo + len(z)] = self.prefix_accs[row][:, None]
            lo += len(z)
        chunk_table, chunk_lo, chunk_hi = lanes.block_chunks([b[0] for b in blocks],
                                                             [len(b[1]) for b in blocks])
        centre = [abs(float(np.mean(offsets[a:b]))) for a, b in zip(chunk_lo, chunk_hi)]
        # Chunks near z̃ = 0 walk the whole horizon: claimed first (see lanes.chunk_order).
        order = np.argsort(np.asarray(centre), kind='stable').astype(np.int64)
        args = (self.tables, chunk_table, chunk_lo, chunk_hi,
                sc.ground, sc.changed, sc.arm, sc.split, sc.n_steps, sc.dt, sc.prm,
                state, acc, offsets)
        threads = numba.get_num_threads() if n_threads is None else n_threads
        lanes.pool().run_tables(args, order, threads if parallel else 1)
        out, lo = [], 0
        for _row, z in blocks:
            out.append(ind.raw_indicators(acc[:, lo:lo + len(z)]))
            lo += len(z)
        return out

    def surface(self, z: np.ndarray, nominal_curve=None, parallel: bool = True,
                n_threads: int | None = None):
        """K(z̃; h) on grid ``z``; returns (Surface, nominal raw indicators or None).

        ``nominal_curve`` (k, fell, reason) already known on ``z``: the nominal row is not
        simulated again. Otherwise the nominal lanes (and, the first time, the
        ideal-contact reference lane) run in the same batch as the candidates.
        """
        sc = self.scenario
        z = np.asarray(z, dtype=float)
        upper = z >= 0.0
        blocks, rows = [], []
        need_reference = sc._reference is None
        if nominal_curve is None:
            zn = z if not need_reference else np.insert(z, z.size // 2, 0.0)
            blocks.append((self.nominal, zn))
            rows.append(self.nominal)
        for i in range(self.heights.size):
            if i != self.nominal:
                blocks.append((i, z[upper]))
                rows.append(i)
        raws = self.raw(blocks, parallel, n_threads)
        nominal_raw = None
        if nominal_curve is None:
            raw = raws[0]
            if need_reference:
                mid = z.size // 2
                sc._reference = {name: v[mid:mid + 1].copy() for name, v in raw.items()}
                raw = {name: np.delete(v, mid) for name, v in raw.items()}
                raws[0] = raw
            nominal_raw = raw
        reference = sc.reference
        half_sole = sc.prm[dyn.P_HALF_SOLE]
        n_h = self.heights.size
        k = np.empty((n_h, z.size))
        fell = np.empty((n_h, z.size), dtype=bool)
        reason = np.empty((n_h, z.size))
        for row, raw in zip(rows, raws):
            kr, fr = ind.cost_and_falls(raw, reference, sc.config.indicator, half_sole)
            if row == self.nominal:
                k[row], fell[row], reason[row] = kr, fr, raw['fall_reason']
            else:
                k[row, upper], fell[row, upper], reason[row, upper] = kr, fr, raw['fall_reason']
        if nominal_curve is not None:
            k[self.nominal], fell[self.nominal], reason[self.nominal] = nominal_curve
        for row in range(n_h):           # z̃ < 0: the nominal runs (module docstring)
            if row != self.nominal:
                k[row, ~upper] = k[self.nominal, ~upper]
                fell[row, ~upper] = fell[self.nominal, ~upper]
                reason[row, ~upper] = reason[self.nominal, ~upper]
        simulated = sum(len(b[1]) for b in blocks)
        return Surface(self.heights.copy(), self.nominal, z, k, fell, reason,
                       simulated), nominal_raw

    def full_row(self, row: int, z: np.ndarray, parallel: bool = True):
        """K and falls of candidate ``row`` simulated on every z̃ (tests of the z̃ < 0 reuse)."""
        raw = self.raw([(row, np.asarray(z, dtype=float))], parallel)[0]
        sc = self.scenario
        k, fell = ind.cost_and_falls(raw, sc.reference, sc.config.indicator,
                                     sc.prm[dyn.P_HALF_SOLE])
        return k, fell, raw
