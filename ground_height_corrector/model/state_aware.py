"""K(z̃) predicted from the robot's current state instead of its periodic gait.

``Scenario`` starts every run in the periodic flat-ground gait two steps before the
changed ground. ``StatePredictor`` starts where the robot is (a ``RobotState``):
at ``phase`` into step 0 of a flat pattern (stance foothold 0), the real ground
under the feet at the state's contact heights, and the next foothold not yet
touched — foothold 1 before touchdown, foothold 2 in double support — and every
later one z̃ off their plan, as in the Scenario. It simulates the rest of the
current step, the touchdown on the changed foothold and ``further_steps`` steps
after it; the single lane up to the first changed-plate sample (the prefix) runs
once from the state, then all z̃ lanes run together from the prefix state — the
structure of ``Scenario.batch``, with the same kernels.

The pattern is flat in the plan frame (all planned heights 0), built once per gait;
an estimate only indexes it by the phase. Height differences between the planned
footholds are not modelled, as in the periodic prediction.

Indicators. The accumulators start at those of normal walking (one step of the
periodic orbit, t_sat reset to 0), so K is never below the cost of walking
normally — as the Scenario's flat prefix makes it for the periodic curve — and
does not depend on how much of the step has passed. Indicators with a reference
use the periodic Scenario's ideal-contact run: the cost of a state already off
its gait is measured against normal walking, not against its own z̃ = 0 run.
From the periodic state at phase 0, with ``further_steps`` making the same
horizon after the change, the K curve is the Scenario's to round-off.

The look-ahead's batch over (δ, h) pairs (``plan_batch``, ``expected_costs``) runs as
one job of the lane pool (``pair_units``): a table per δ shared by its apexes, a raised
apex re-sampling only its swing's rows, the pairs' prefixes packed eight to a chunk
(``packed_prefix``), and the lanes of one δ's pairs run on together once they read
the same table; every lane bit for bit its own ``cost`` run.
"""

from __future__ import annotations

import functools
import threading

import numba
import numpy as np

from ground_height_corrector.model import dynamics as dyn
from ground_height_corrector.model import indicators as ind
from ground_height_corrector.model import lanes
from ground_height_corrector.model import pair_units
from ground_height_corrector.model.pattern import (GAIT_SWING_HEIGHT, PlanSampler,
                                                   build_pattern)
from ground_height_corrector.model.pattern import swing_rows as pattern_swing_rows
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.model.scenario import ground_schedule

DEFAULT_FURTHER_STEPS = 2


class StatePredictor:
    """State-aware runs for the gait of one ``Scenario`` (its dt, parameters, periodic state)."""

    def __init__(self, scenario, further_steps: int = DEFAULT_FURTHER_STEPS):
        if further_steps < 0:
            raise ValueError('further_steps must be >= 0')
        self.config = scenario.config
        self.gait = scenario.gait
        self.dt = scenario.dt
        self.prm = scenario.prm
        self.samples = scenario.samples_per_step
        self.further_steps = int(further_steps)
        self.periodic = scenario.initial_state.copy()
        self.reference = scenario.reference
        self.half_sole = float(self.prm[dyn.P_HALF_SOLE])
        s = self.samples
        # Changed foothold c = 1 or 2; the run ends further_steps steps after step c.
        horizon = (2 + self.further_steps) * self.gait.step_duration
        self.pattern = build_pattern(self.gait, self.config.robot, self.dt, horizon)
        self.table = self.pattern.table
        self.plate_index = self.pattern.plate + 1          # into a heights array
        # Heights per foothold (index j + 1), long enough for the pattern's body height too.
        self._heights = np.zeros(max(self.pattern.planned.size, self.pattern.plate.max() + 2))
        self.changed, self.split, self.end = {}, {}, {}
        for c in (1, 2):
            _, changed, arm = ground_schedule(self.pattern, self._heights, c)
            self.changed[c] = changed
            self.split[c] = self.pattern.switch_sample(c)
            self.end[c] = (c + self.further_steps) * s
        self.arm = arm
        self.touchdown_sample = self.gait.t_ss / self.dt
        robot = self.config.robot
        self.masses = np.array([robot.body_mass, robot.foot_mass, robot.foot_mass])
        # Accumulators of normal walking: one step of the periodic orbit, t_sat and the
        # unmet-moment impulse counted from now on.
        flat = np.zeros((s + 1, 2))
        orbit = self.periodic.reshape(4, 1).copy()
        self.normal_acc = dyn.new_accumulators(1)
        dyn.simulate_lanes_serial(self.table, flat, flat, flat, 0, s, self.dt, self.prm, orbit,
                                  self.normal_acc, np.zeros(1))
        self.normal_acc[dyn.A_TSAT] = 0.0
        self.normal_acc[dyn.A_UNMET] = 0.0
        self._local = threading.local()

    # -- where a state sits in the pattern ---------------------------------------------
    def phase_sample(self, phase: float) -> int:
        """Integrator sample of ``phase`` [s] in step 0 (nearest, within the step)."""
        return int(min(max(round(phase / self.dt), 0), self.samples - 1))

    def changed_foothold(self, n0: int) -> int:
        """Return the next foothold not yet touched from sample n0: 1 before touchdown, else 2."""
        return 1 if n0 < self.touchdown_sample else 2

    def plans(self, state: RobotState, c: int, next_plan: float | None) -> np.ndarray | None:
        """Planned heights per foothold (index j + 1) relative to the stance plan, or None (flat).

        The changed foothold and every later one are planned at ``next_plan`` (in the
        frame of ``state.stance_plan``); the other foot's foothold at ``other_plan``.
        """
        if state.stance_plan is None or next_plan is None:
            return None
        plans = self._heights.copy()
        plans[c + 1:] = next_plan - state.stance_plan
        other = state.other_plan - state.stance_plan
        plans[0] = other                     # foothold −1: the rear foot's, before swing
        if c == 2:
            plans[2] = other                 # foothold 1: just landed on, double support
        return plans

    def ground(self, state: RobotState, c: int, plans: np.ndarray | None = None) -> np.ndarray:
        """Per-sample real ground under each foot: plan + the state's contact heights.

        The changed footholds stand at their plan; a lane adds its z̃.
        """
        heights = self._heights.copy() if plans is None else plans.copy()
        heights[0] += state.other_height     # foothold −1: the rear foot's, before swing
        heights[1] += state.stance_height    # foothold 0: the stance foot's
        if c == 2:
            heights[2] += state.other_height  # foothold 1: just landed on, double support
        return np.ascontiguousarray(heights[self.plate_index])

    def _grounds(self, state: RobotState, c: int, plans: np.ndarray) -> np.ndarray:
        """``ground`` of every row of ``plans`` (one plan per row) at once, elementwise.

        Into a buffer kept per thread (half a megabyte for eleven offsets, which a fresh
        array page-faults in every answer); valid until this thread's next call.
        """
        heights = plans.copy()
        heights[:, 0] += state.other_height
        heights[:, 1] += state.stance_height
        if c == 2:
            heights[:, 2] += state.other_height
        buffer = getattr(self._local, 'grounds', None)
        if buffer is None or buffer.shape[0] < len(plans):
            buffer = np.empty((len(plans), *self.plate_index.shape))
            self._local.grounds = buffer
        out = buffer[:len(plans)]
        # mode='clip': the indices are in range, and 'raise' would buffer the whole output.
        np.take(heights, self.plate_index, axis=1, out=out, mode='clip')
        return out

    @functools.cached_property
    def _plan_tables(self) -> PlanSampler:
        # Planned (non-flat) tables: the look-ahead builds one per candidate plan over the
        # same rows, so the clock-dependent part of the pattern is computed once, on the
        # first planned table (the flat-plan K of ``cost`` never needs one).
        return PlanSampler(self.gait, self.dt, self.table.shape[0], self.masses,
                           self.config.robot.body_pitch_inertia)

    def rows_read(self, n0: int, c: int) -> tuple[int, int]:
        """Table rows (lo, hi) a run from sample n0 to the horizon's end reads.

        A run up to sample n1 reads rows up to 2 (n1 − 1) + 2 (RK4's end of step).
        """
        return 2 * n0, min(2 * self.end[c] + 1, self.table.shape[0])

    def table_for(self, plans: np.ndarray | None, n0: int, c: int,
                  swing_height: float | None = None) -> np.ndarray:
        """Pattern table of the plan (the flat one if None or level).

        A planned table has only the rows ``rows_read(n0, c)`` filled; the others are
        not initialised. ``swing_height``: the apex of the swing onto foothold c
        (``swing_rows``) instead of the gait's; every other swing keeps the gait's.
        """
        raised = swing_height is not None and swing_height != self.gait.swing_height
        if (plans is None or not np.any(plans)) and not raised:
            return self.table
        rows = self.rows_read(n0, c)
        table = np.empty_like(self.table)
        if plans is None or not np.any(plans):
            plans = self._heights
            table[rows[0]:rows[1]] = self.table[rows[0]:rows[1]]
        else:
            self._plan_tables.fill(table, plans, *rows)
        if raised:
            lo, hi = self.swing_rows(c, within=rows)
            if hi > lo:
                self._plan_tables.fill(table, plans, lo, hi, swing_height=swing_height)
        return table

    def swing_rows(self, c: int, within: tuple[int, int] | None = None) -> tuple[int, int]:
        """Half-sample rows (lo, hi) of the swing onto foothold c (``pattern.swing_rows``).

        Only these rows depend on that swing's apex. ``within``: clipped to these rows
        (``rows_read``); empty (hi <= lo) if the swing lies outside them.
        """
        lo, hi = pattern_swing_rows(self.gait, self.dt, c, self.table.shape[0])
        if within is not None:
            lo, hi = max(lo, within[0]), min(hi, within[1])
        return lo, hi

    def prefix(self, state: RobotState, next_plan: float | None = None,
               swing_height: float | None = None):
        """Run ``state`` up to the first changed-plate sample.

        Returns (c, start sample of the batch, ground, state (4,), accumulators (N_ACC,),
        table). ``swing_height``: see ``table_for``.
        """
        n0 = self.phase_sample(state.phase)
        c = self.changed_foothold(n0)
        plans = self.plans(state, c, next_plan)
        table = self.table_for(plans, n0, c, swing_height)
        ground = self.ground(state, c, plans)
        vec = np.array(state.vector, dtype=np.float64).reshape(4, 1)
        acc = self.normal_acc.copy()
        split = max(n0, self.split[c])
        if split > n0:
            dyn.simulate_lanes_serial(table, ground, self.changed[c], self.arm, n0, split,
                                      self.dt, self.prm, vec, acc, np.zeros(1))
        return c, split, ground, vec[:, 0], acc[:, 0], table

    def _table_buffers(self, count: int, own: int) -> tuple[np.ndarray, np.ndarray]:
        """(count, rows, columns) and (own, rows, columns) table buffers, kept per thread.

        The look-ahead fills one table per δ and the swing rows of each raised pair for
        every estimate; reusing the buffer saves allocating (and page-faulting)
        megabytes each time. Per thread, so that two threads answering at once (the
        node's worker and a tool, a test) never share one candidate's table during a
        batch. Both are views of one buffer.
        """
        buffers = getattr(self._local, 'tables', None)
        if buffers is None or buffers.shape[0] < count + own:
            buffers = np.empty((count + own, *self.table.shape))
            self._local.tables = buffers
        return buffers[:count], buffers[count:count + own]

    def arm_from(self, c: int, start: int) -> np.ndarray:
        """Plate-switch flags for a batch from ``start``.

        A state past the switch onto foothold c has its swing foot over the changed
        plate already: the toe-stub check (is the foot below it?) runs at the first
        sample instead of at the switch it did not see.
        """
        if start <= self.split[c]:
            return self.arm
        arm = self.arm.copy()
        arm[start, c % 2] = 1.0
        return arm

    # -- batches ---------------------------------------------------------------------------
    def batch_many(self, states, offsets: np.ndarray, parallel: bool = True,
                   n_threads: int | None = None, next_plan: float | None = None,
                   swing_height: float | None = None) -> dict[str, np.ndarray]:
        """Raw indicators, shape (len(states), len(offsets)), of every state at every z̃.

        All states must reach the batch at the same sample on the same ground (same
        phase group and contact heights, or phases past the plate switch are not
        mixed with earlier ones); all their lanes then run as one batch. With
        ``next_plan`` and states that carry their plan, the runs walk that plan;
        ``swing_height``: the apex of the swing onto the changed foothold (``table_for``).
        """
        offsets = np.ascontiguousarray(offsets, dtype=np.float64)
        prefixes = [self.prefix(s, next_plan, swing_height) for s in states]
        c, split, ground = prefixes[0][:3]
        table = prefixes[0][5]
        for other in prefixes[1:]:
            if other[0] != c or other[1] != split or not np.array_equal(
                    other[2][split:], ground[split:]) or other[5] is not table:
                raise ValueError('states of one batch must share the changed foothold, the '
                                 'batch start and the ground after it')
        n = offsets.size
        state = np.repeat(np.stack([p[3] for p in prefixes], axis=1), n, axis=1)
        acc = np.repeat(np.stack([p[4] for p in prefixes], axis=1), n, axis=1)
        all_offsets = np.tile(offsets, len(prefixes))
        args = (table, ground, self.changed[c], self.arm_from(c, split), split, self.end[c],
                self.dt,
                self.prm, state, acc, all_offsets)
        if parallel:
            lanes.pool().run(args, numba.get_num_threads() if n_threads is None else n_threads)
        else:
            dyn.simulate_lanes_serial(*args)
        raw = ind.raw_indicators(acc)
        return {name: v.reshape(len(prefixes), n) for name, v in raw.items()}

    def cost_many(self, states, offsets: np.ndarray, indicator=None, parallel: bool = True,
                  n_threads: int | None = None, next_plan: float | None = None,
                  swing_height: float | None = None):
        """(K, raw) of ``batch_many``, K with ``indicator`` (default: the config's)."""
        raw = self.batch_many(states, offsets, parallel, n_threads, next_plan, swing_height)
        indicator = self.config.indicator if indicator is None else indicator
        flat = {name: v.reshape(-1) for name, v in raw.items()}
        k = ind.cost(flat, self.reference, indicator, self.half_sole)
        return k.reshape(len(states), -1), raw

    def cost(self, state: RobotState, offsets: np.ndarray, indicator=None,
             parallel: bool = True, n_threads: int | None = None,
             next_plan: float | None = None, swing_height: float | None = None):
        """(K(z̃), raw indicators) over ``offsets`` from one state.

        ``next_plan``: the planned height of the next foothold, in the frame of the
        state's ``stance_plan`` (ignored for a state without its plan: flat plan).
        ``swing_height``: the apex of the swing onto that foothold (default: the gait's).
        """
        k, raw = self.cost_many([state], offsets, indicator, parallel, n_threads, next_plan,
                                swing_height)
        return k[0], {name: v[0] for name, v in raw.items()}

    def expected_costs(self, state: RobotState, mu: float, candidates, nodes, weights,
                       indicator=None, parallel: bool = True, n_threads: int | None = None,
                       with_falls: bool = False, swing_heights=None):
        """J(δ) = Σ_q w_q K(e_q − δ) for each candidate offset δ, each walking its own plan.

        The K of one z̃ depends on the plan too (the swing apex is h above the higher
        planned foothold, the body follows the plan), so with a state that carries
        its plan each candidate plans the next foothold at μ + δ and its runs meet
        the real ground at μ + e_q (error nodes e_q, weights w_q, relative to μ).
        ``with_falls``: return (J, P) with P(δ) = Σ_q w_q fell_q, the fall probability.
        ``swing_heights``: per candidate, the apex of its swing onto that foothold.
        K and the fall mask of all lanes at once (elementwise, so each lane's as alone).
        """
        nodes = np.asarray(nodes, dtype=np.float64)
        acc = self._plan_lanes(state, mu, candidates, nodes, parallel, n_threads,
                               swing_heights)
        indicator = self.config.indicator if indicator is None else indicator
        k, fell = ind.cost_and_falls(ind.raw_indicators(acc), self.reference, indicator,
                                     self.half_sole)
        n = nodes.size
        out = np.empty(len(candidates))
        falls = np.empty(len(candidates))
        for i in range(len(candidates)):
            out[i] = float(np.dot(weights, k[i * n:(i + 1) * n]))
            falls[i] = float(np.dot(weights, fell[i * n:(i + 1) * n]))
        return (out, falls) if with_falls else out

    def plan_batch(self, state: RobotState, mu: float, candidates, nodes: np.ndarray,
                   parallel: bool = True, n_threads: int | None = None,
                   swing_heights=None) -> list[dict]:
        """Raw indicators per candidate δ of the runs at z̃ = nodes − δ on the plan μ + δ.

        Every lane is bit for bit the run ``cost(state, nodes − δ, next_plan=μ + δ,
        swing_height=h)`` makes (tested). ``swing_heights``: candidate i swings onto the
        changed foothold at apex ``swing_heights[i]`` (default: the gait's, every one).
        How the batch shares its work: ``_plan_lanes``.
        """
        nodes = np.asarray(nodes, dtype=np.float64)
        acc = self._plan_lanes(state, mu, candidates, nodes, parallel, n_threads,
                               swing_heights)
        n = nodes.size
        return [ind.raw_indicators(acc[:, i * n:(i + 1) * n]) for i in range(len(candidates))]

    def _plan_lanes(self, state: RobotState, mu: float, candidates, nodes: np.ndarray,
                    parallel: bool, n_threads: int | None, swing_heights) -> np.ndarray:
        """Accumulators (N_ACC, len(candidates) · nodes.size) of the pairs' lanes.

        One job of the lane pool (``pair_units``): one table per distinct δ, shared by
        its pairs; a pair at a raised apex samples only its swing's rows again; then
        each pair's prefix from the state and its lanes from the prefix.
        """
        n0 = self.phase_sample(state.phase)
        c = self.changed_foothold(n0)
        split = max(n0, self.split[c])
        n, count = nodes.size, len(candidates)
        h0 = self.gait.swing_height
        apexes = np.full(count, h0) if swing_heights is None else np.asarray(
            swing_heights, dtype=np.float64)
        if apexes.shape != (count,):
            raise ValueError('one swing height per candidate')
        deltas = {}                            # δ -> its table's index, in first-seen order
        pair_delta = np.array([deltas.setdefault(float(d), len(deltas)) for d in candidates],
                              dtype=np.int64)
        # Pairs in the batch sorted by δ (stable), so that the lanes of one δ's pairs are
        # adjacent for its tail unit; the accumulators go back to the callers' order.
        perm = np.argsort(pair_delta, kind='stable')
        pair_delta = pair_delta[perm]
        apexes = apexes[perm]
        plans = [self.plans(state, c, mu + delta) for delta in deltas]
        flat = np.array([p is None or not np.any(p) for p in plans])
        heights = np.stack([self._heights if p is None else p for p in plans])
        grounds = self._grounds(state, c, heights)
        rows = self.rows_read(n0, c)
        self._plan_tables.check(*rows, heights.shape[1])
        kernel_arrays = self._plan_tables.kernel_arrays()
        raised = apexes != h0
        pair_own = np.where(raised, np.cumsum(raised) - 1, -1).astype(np.int64)
        gaits = np.repeat(kernel_arrays[-1].reshape(1, -1), count, axis=0)
        gaits[:, GAIT_SWING_HEIGHT] = apexes
        swing_lo, swing_hi = self.swing_rows(c, within=rows)
        end = self.end[c]
        raised_a, raised_b = pair_units.raised_samples(swing_lo, swing_hi, n0, end)
        tail_from = max(raised_b, split)
        group_size = np.bincount(pair_delta, minlength=len(deltas)).astype(np.int64)
        group_hi = np.cumsum(group_size) * n
        group_lo = group_hi - group_size * n
        groups = -(-count // dyn.VECTOR_LANES)      # prefix groups (pair_units)
        if tail_from >= end:
            group_size[:] = np.minimum(group_size, 1)   # no tail: every pair runs to the end
        tables, own_tables = self._table_buffers(len(deltas), int(raised.sum()))
        state_lanes = np.empty((4, count * n))
        acc = np.empty((dyn.N_ACC, count * n))
        offsets = np.ascontiguousarray(
            np.concatenate([nodes - candidates[k] for k in perm]), dtype=np.float64)
        args = (tables, own_tables, self.table, flat, heights, grounds, *rows, *kernel_arrays,
                pair_delta, pair_own, gaits, swing_lo, swing_hi, raised_a, raised_b,
                tail_from, group_lo, group_hi, group_size,
                np.zeros(len(deltas), dtype=np.int64), np.zeros(len(deltas), dtype=np.int64),
                np.empty((4, count)), np.empty((dyn.N_ACC, count)),
                np.zeros(groups, dtype=np.int64), self.changed[c], self.arm,
                self.arm_from(c, split), n0, split, end, self.dt,
                self.prm, np.array(state.vector, dtype=np.float64),
                self.normal_acc[:, 0].copy(), offsets, state_lanes, acc, n)
        threads = (numba.get_num_threads() if n_threads is None else n_threads) \
            if parallel else 1
        # Tables first in the claim order, then the prefix groups; a single pair has no work
        # to share (its unit waits for its table), so it runs on the calling thread alone.
        order = np.arange(len(deltas) + groups + count, dtype=np.int64)
        lanes.pool().run_kernel(pair_units.pair_units, args, order, min(threads, count))
        out = np.empty_like(acc)
        out[:, (perm[:, None] * n + np.arange(n)).reshape(-1)] = acc
        return out

    # -- states of the model itself ----------------------------------------------------------
    def orbit_state(self, phase: float = 0.0) -> RobotState:
        """Return the periodic flat-ground gait's state at ``phase`` (on its plan: heights 0)."""
        n0 = self.phase_sample(phase)
        vec = self.periodic.reshape(4, 1).copy()
        flat = np.zeros((n0 + 1, 2))
        dyn.simulate_lanes_serial(self.table, flat, flat, flat, 0, n0, self.dt, self.prm, vec,
                                  dyn.new_accumulators(1), np.zeros(1))
        return RobotState.from_vector(vec[:, 0], n0 * self.dt)
