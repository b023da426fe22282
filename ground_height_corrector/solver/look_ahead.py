"""The look-ahead from the robot's state: the candidate offset that walks best from here.

The periodic answer assumes the robot is in its flat-ground gait when the next
foot lands. The look-ahead starts where the robot is (a ``RobotState`` with its
footholds' plans) and walks each candidate offset δ of ``solver.plan_offsets`` on
its own plan — the next foothold planned at μ + δ, the swing h above the higher
planned foothold — through the touchdown and ``solver.plan_further_steps`` steps,
against ``solver.plan_nodes`` error nodes of equal probability
(``StatePredictor.expected_costs``). It plans with the δ of least expected cost.

The risk gate (``solver.plan_min_risk``): δ = 0 is walked first (one unit of the
batch, bit for bit its run in it); where planning at μ falls with less than this
probability the state is calm and the periodic answer, which integrates all of p,
answers instead (counted ``plan_calm``): five nodes reach ±1.3 σ and cannot see a
tail risk where none of them falls.

With swing heights on, every offset is walked at every apex h (one batch); the pair
of least J(δ, h) + price wins, and its h is raised to the periodic surface's choice
at that ẑ where that is higher: the nodes see the state, the surface all of p.
Each of these choices won a paired closed-loop study (doc/state_aware, doc/swing_height).
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time

import numpy as np

from ground_height_corrector.model import robot_state
from ground_height_corrector.model import state_aware
from ground_height_corrector.model.robot_state import RobotState
from ground_height_corrector.optimize import Optimum, quantile_nodes
from ground_height_corrector.solver import swing_choice
from ground_height_corrector.solver.curves import walking_key
from ground_height_corrector.solver.periodic import passthrough, PeriodicAnswer
from ground_height_corrector.solver.solution import Solution


class LookAhead:
    """The look-ahead answer from a robot state, gated by the state's risk."""

    def __init__(self, periodic: PeriodicAnswer):
        self.periodic = periodic
        self.cache = periodic.cache
        self.config = periodic.config
        self._predictors: collections.OrderedDict[tuple, state_aware.StatePredictor] = (
            collections.OrderedDict())
        self.state_rejections: collections.Counter = collections.Counter()
        self.plan_calm = 0      # look-aheads answered periodically (solver.plan_min_risk)

    def predictor(self, walking=None, further_steps: int | None = None
                  ) -> state_aware.StatePredictor:
        """Return the (cached) state-aware predictor of a walking-parameter set.

        ``further_steps``: steps simulated after the touchdown (default
        ``solver.plan_further_steps``).
        """
        walking = self.config.walking if walking is None else walking
        further = (self.config.solver.plan_further_steps if further_steps is None
                   else int(further_steps))
        key = (walking_key(walking), further)
        with self.cache.lock:
            predictor = self._predictors.get(key)
            if predictor is not None:
                self._predictors.move_to_end(key)
                return predictor
        predictor = state_aware.StatePredictor(self.cache.scenario(walking), further)
        self.cache.remember(self._predictors, key, predictor)
        return predictor

    def validate_state(self, state: RobotState | None, walking=None, now: float | None = None,
                       max_age: float | None = None) -> str | None:
        """Why the look-ahead cannot start from ``state``, or None.

        ``robot_state.validate``'s reasons, and ``no_plan``: the look-ahead walks each
        candidate on the robot's own plan, so it needs the footholds' planned heights.
        """
        walking = self.config.walking if walking is None else walking
        reason = robot_state.validate(state, walking_key(walking)[1], self.config.falls,
                                      self.config.solver.max_half_width, now, max_age)
        if reason is None and state.stance_plan is None:
            return 'no_plan'
        return reason

    def solve(self, mu: float, sigma: float, walking=None, state: RobotState | None = None,
              candidates=None, nodes: int | None = None, now: float | None = None,
              max_age: float | None = None, distribution=None, gate: bool = True
              ) -> Solution:
        """Best of ``candidates`` offsets [m], each walking its own plan (source 'state_plan').

        ``candidates``, ``nodes``: default ``solver.plan_offsets``, ``solver.plan_nodes``.
        A missing, stale or implausible state gets the periodic answer, with the reason
        in ``Solution.state_rejected`` and counted in ``state_rejections``.
        ``distribution``: p to plan with instead of the configured family for σ.
        ``gate``: False skips the risk gate: the whole batch runs (the node's warm-up).
        """
        start = time.perf_counter()
        walking = self.config.walking if walking is None else walking
        reason = self.validate_state(state, walking, now, max_age)
        if reason is not None:
            with self.cache.lock:
                self.state_rejections[reason] += 1
            answer = self.periodic.solve(mu, sigma, walking, distribution=distribution)
            return dataclasses.replace(answer, state_rejected=reason)
        if not (sigma >= self.config.solver.min_sigma):
            return passthrough(mu, sigma, start)
        sol = self.config.solver
        candidates = sol.plan_offsets if candidates is None else candidates
        nodes = sol.plan_nodes if nodes is None else nodes
        distribution = self.cache.distribution(sigma) if distribution is None else distribution
        e, w = quantile_nodes(distribution, max(2, nodes))
        predictor = self.predictor(walking)
        # No early wake-up of the pool's helpers: most states are calm and need none, and
        # a helper woken now takes the GIL whenever this thread lets it go (a NumPy call,
        # numba's thread-count setter), which on a busy machine stalled the answer by
        # milliseconds; a risky state's batch wakes them when it is posted. Every batch
        # here names its threads, so numba's own thread count is left alone.
        probe = None
        if gate and sol.plan_min_risk > 0.0 and 0.0 in candidates:
            # A calm state costs this one unit and the (usually cached) periodic answer
            # instead of the whole look-ahead; a risky one keeps the unit's result, so the
            # batch does not walk it again.
            probe = predictor.expected_costs(state, mu, [0.0], e, w,
                                             n_threads=self.cache.num_threads, with_falls=True)
            if probe[1][0] < sol.plan_min_risk:
                self.cache.release()           # a caller's prepare(): no lane work follows
                return self._calm_answer(mu, sigma, walking, distribution, e.size, start)
        if self.cache.swing_heights:
            return self._with_swing(predictor, state, mu, sigma, walking, candidates, e, w,
                                    start, distribution, probe)
        known = None if probe is None else (list(candidates).index(0.0), probe)
        costs, _falls = self._expected_costs(predictor, state, mu, candidates, e, w, known)
        best = costs.min()
        ties = [i for i, c in enumerate(costs) if c <= best + 1e-12 * max(1.0, abs(best))]
        offset = float(candidates[min(ties, key=lambda i: abs(candidates[i]))])
        return Solution(mu, sigma, mu + offset, offset, 'state_plan', len(candidates) * e.size,
                        1e3 * (time.perf_counter() - start))

    def _expected_costs(self, predictor, state: RobotState, mu: float, deltas, e, w,
                        known=None, swing_heights=None) -> tuple[np.ndarray, np.ndarray]:
        """(J, P_fall) of each candidate δ (at its swing apex), all in one batch.

        ``known``: (index, (J, P_fall) arrays of one entry) of a candidate already walked
        (the risk gate's probe), spliced in instead of walked again: each candidate's
        lanes are bit for bit its own run (``StatePredictor.plan_batch``).
        """
        threads = self.cache.num_threads
        if known is None:
            return predictor.expected_costs(state, mu, deltas, e, w, n_threads=threads,
                                            with_falls=True, swing_heights=swing_heights)
        index, (cost, fall) = known
        rest = [k for k in range(len(deltas)) if k != index]
        if not rest:
            return cost, fall
        costs, falls = predictor.expected_costs(
            state, mu, [deltas[k] for k in rest], e, w, n_threads=threads, with_falls=True,
            swing_heights=None if swing_heights is None else [swing_heights[k] for k in rest])
        return np.insert(costs, index, cost[0]), np.insert(falls, index, fall[0])

    def _calm_answer(self, mu: float, sigma: float, walking, distribution, simulated: int,
                     start: float) -> Solution:
        """Answer periodically for a state whose probe at μ showed too little risk.

        ``simulated``: the probe's lanes, added to the answer's count.
        """
        with self.cache.lock:
            self.plan_calm += 1
        answer = self.periodic.solve(mu, sigma, walking, distribution=distribution)
        return dataclasses.replace(answer, simulated=answer.simulated + simulated,
                                   compute_ms=1e3 * (time.perf_counter() - start))

    def _with_swing(self, predictor, state: RobotState, mu: float, sigma: float, walking,
                    candidates, e: np.ndarray, w: np.ndarray, start: float, distribution,
                    probe=None) -> Solution:
        """Answer from the look-ahead over pairs (δ, h): every offset at every swing apex.

        Each candidate δ is walked from the state with the swing onto the changed
        foothold at each apex h of ``solver.swing_heights`` and the nominal
        ``walking.swing_height`` h₀, all pairs in one batch, against the same error
        nodes. The pair of least J(δ, h) + price wins (ties keep h₀, then the smallest
        |δ|); h is then the higher of the pair's and the periodic surface's choice at
        that δ. The risks are the look-ahead's own: J and P_fall at (δ, h), and at
        (μ, h₀) the pair (0, h₀) (δ = 0 is a candidate) or, without one, NaN.
        ``probe``: the risk gate's (J, P_fall) of that pair, not walked again.
        """
        sol = self.config.solver
        h0 = float(walking.swing_height)
        apexes = sorted(set(self.cache.swing_heights) | {h0})
        deltas = [float(d) for d in candidates]
        pair_d = deltas * len(apexes)
        pair_h = [h for h in apexes for _ in deltas]
        nominal = apexes.index(h0)
        zero = deltas.index(0.0) if 0.0 in deltas else None
        known = None if probe is None else (nominal * len(deltas) + zero, probe)
        costs, falls = self._expected_costs(predictor, state, mu, pair_d, e, w, known, pair_h)
        costs = costs.reshape(len(apexes), len(deltas))
        falls = falls.reshape(len(apexes), len(deltas))
        price = np.array([sol.swing_cost * abs(h - h0) / 0.01 for h in apexes])
        total = costs + price[:, None]
        best = total.min()
        tol = 1e-12 * max(1.0, abs(best))
        ties = [(apexes[a] != h0, abs(deltas[d]), a, d) for a in range(len(apexes))
                for d in range(len(deltas)) if total[a, d] <= best + tol]
        _, _, a, d = min(ties)
        offset = deltas[d]
        h_tails, more = self._periodic_swing_at(walking, sigma, distribution, offset)
        a = max(a, int(np.argmin([abs(h - h_tails) for h in apexes])))
        at_mu = (math.nan, math.nan) if zero is None else (
            float(costs[nominal, zero]), float(falls[nominal, zero]))
        optimum = Optimum(mu + offset, offset, float(costs[a, d]), at_mu[0],
                          np.asarray(deltas), costs[nominal].copy(), float(falls[a, d]),
                          at_mu[1], self.config.indicator.objective)
        return Solution(mu, sigma, mu + offset, offset, 'state_plan',
                        len(pair_d) * e.size + more, 1e3 * (time.perf_counter() - start),
                        optimum=optimum, swing_height=float(apexes[a]),
                        swing_expected_cost=float(costs[a, d]),
                        swing_fall_probability=float(falls[a, d]))

    def _periodic_swing_at(self, walking, sigma: float, distribution, offset: float
                           ) -> tuple[float, int]:
        """(h, lanes simulated): the periodic K(z̃; h)'s apex at the look-ahead's ``offset``.

        On the cached periodic curve and swing surface of this gait. For a gait not seen
        before this simulates the periodic surface on top of the look-ahead: about twice
        the answer's cost (doc/swing_height).
        """
        cache = self.cache
        curve, simulated, _source = cache.curve(walking, cache.half_width(sigma, distribution))
        surface, more = cache.ensure_swing_surface(curve)
        h, _cost, _p_fall = swing_choice.choose_at(self.config, distribution, offset, surface,
                                                   curve)
        return h, simulated + more
