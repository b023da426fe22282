"""Answer the replica's requests in the order of the node's recorded ``~/solver_events``."""

from __future__ import annotations

import collections
import dataclasses
import math

from ground_height_corrector.model import params
from ground_height_corrector.replay.replica import NodeReplica, Request
from ground_height_corrector.replay.rows import reproduces, TOLERANCE
from ground_height_corrector.solver import walking_key

STALE = 4                  # replaced curves per walking-parameter set a look-up may have seen


class SolverEvents:
    """The node's order of solves and answers, applied to a :class:`NodeReplica`.

    The replica (built with ``events=True``) has turned the inputs into requests;
    this answers them as the events say, keeping the curves the solves replaced.
    """

    def __init__(self, replica: NodeReplica):
        # The replica's own solver, policy and counters: the events move its cache on.
        self.replica = replica
        self.solver = replica.solver
        self.policy = replica.policy
        self.counts = replica.counts
        self.requests = replica.requests
        self._replaced: dict[tuple, list] = {}  # walking key -> curves solves replaced

    def apply(self, events: list) -> None:
        """Answer the requests in the order of the node's ``~/solver_events``.

        ``events``: (kind, source, key, μ, σ, walking key or None) in publication order.
        A ``solve`` event runs the worker's solve of that estimate and puts its curve in
        the cache (the worker solves one estimate at a time, so the cache it starts from
        is the one all earlier solves left); an ``answer`` event gives the estimate the
        answer of its source: the worker's solution, a cache look-up, the deadline
        fallback or μ. The worker stores its curve just before it reports the solve, so a look-up
        that ran in between may already have seen it: if the cache does not give the
        recorded answer and the next solve's curve does, that solve is applied first
        (counted as ``early_commits``). The (μ, σ) the node planned with is in each
        event; where the replayed sensor model gives another p (a touchdown the node
        handled after the estimate, or before it, unlike the bag's order), the node's
        is used and the estimate counted in ``sensor_model_differs``; so are the walking
        parameters (``walking_differs``).
        """
        solves = collections.deque(i for i, e in enumerate(events) if e[0] == 'solve')
        ahead: dict[int, object] = {}      # event index -> solution applied early
        for index, (kind, source, key, mu, sigma, walking) in enumerate(events):
            request = self._event_request(key, kind, mu, sigma, walking)
            if request is None:
                self.counts['events_unpaired'] += 1
                continue
            if kind == 'solve':
                while solves and solves[0] <= index:
                    solves.popleft()
                solution = ahead.pop(index, None)
                if solution is None:
                    solution = self._worker_solve(request)
                request.solution = solution if solution is not None else 'gait_falls'
                continue
            if request.state != 'pending':
                continue
            worker = request.solution is not None and not source.startswith(
                ('fallback_', 'cache', 'table', 'passthrough'))
            if source == 'passthrough':
                self.replica.answer(request, request.row.mu, 0.0, 'passthrough')
            elif worker:
                self._answer_from(request, request.solution, source)
            else:
                if not self._explains(request, source) and solves:
                    self._commit_early(request, source, events, solves[0], ahead)
                if not self._answer_stale(request, source):
                    self._answer_immediate(request, source)
            request.row.recorded_source = source

    def _commit_early(self, request, source, events, following, ahead) -> None:
        """Apply the next solve before ``request``'s look-up if that explains its answer."""
        _, _, key, mu, sigma, walking = events[following]
        pending = self._event_request(key, 'solve', mu, sigma, walking)
        solution = None if pending is None else self._worker_solve(pending, commit=False)
        if solution is None or solution.curve is None:
            return
        held = self.solver.peek_curve(solution.curve.walking)
        self.solver.store(solution.curve)
        if self._explains(request, source):
            self._commit(solution, held)
            ahead[following] = solution
            self.counts['early_commits'] += 1
        elif held is not None:
            self.solver.store(held)
        else:
            self.solver.forget(solution.curve.walking)

    def _event_request(self, key, kind, mu, sigma, walking=None) -> Request | None:
        """Find the request an event is about; its (μ, σ) become the node's.

        The first estimate of that stamp and frame not solved (``solve``) or not
        answered (``answer``) yet.
        """
        request = None
        for candidate in self.requests.get(key, ()):
            if (candidate.solution is None if kind == 'solve'
                    else candidate.state == 'pending'):
                request = candidate
                break
        if request is None:
            return None
        if not request.row.planned_checked:
            request.row.planned_checked = True
            self.counts['planned_checked'] += 1
            if (mu, sigma) != (request.mu, request.sigma):
                self.counts['sensor_model_differs'] += 1
            if walking is not None and walking != walking_key(request.walking):
                # The node handled a walking_parameters message on the other side of
                # this estimate than the bag's log times say.
                self.counts['walking_differs'] += 1
        request.mu, request.sigma = mu, sigma
        if walking is not None and walking != walking_key(request.walking):
            request.walking = dataclasses.replace(
                request.walking, **dict(zip(params.WALKING_FIELDS, walking)))
        return request

    def _worker_solve(self, request: Request, commit: bool = True):
        """Run the worker's solve (None: the model falls with the gait, no curve)."""
        if self.policy.gait_falls(request.walking) is not None:
            return None
        solution = self.solver.solve(request.mu, request.sigma, request.walking,
                                     commit=False, distribution=request.distribution)
        if commit:
            self._commit(solution)
        return solution

    def _commit(self, solution, held=None) -> None:
        """Put a solve's curve in the cache, keeping the ones it replaces (``_answer_stale``)."""
        if solution.curve is not None:
            key = solution.curve.walking
            held = self.solver.peek_curve(key) if held is None else held
            if held is not None:
                replaced = self._replaced.setdefault(key, [])
                replaced.append(held)
                del replaced[:-STALE]
        self.solver.commit(solution)

    def _answer_stale(self, request: Request, source: str) -> bool:
        """Answer from a curve the cache held before the last solves, if that explains it.

        The executor looks a cached answer up before it takes the dispatcher's lock to
        send it; a solve the worker reported meanwhile comes first in the events although
        the look-up still saw the curve it replaced. Only a look-up that the cache as it
        is does not explain is tried against the replaced curves (newest first); the
        last offset stays the later solve's, as in the node. Counted as ``stale_lookups``.
        """
        row = request.row
        if source != 'cache' or math.isnan(row.recorded) or self._explains(request, source):
            return False
        for curve in reversed(self._replaced.get(walking_key(request.walking), ())):
            solution = self.replica.solve_with(request, curve)
            if reproduces(solution, row.recorded):
                self.counts['stale_lookups'] += 1
                self._answer_from(request, solution, source)
                return True
        return False

    def _explains(self, request: Request, source: str) -> bool:
        """Tell whether the cache as it is now gives the recorded answer (no change to it)."""
        recorded = request.row.recorded
        if math.isnan(recorded):
            return True
        if source.startswith('fallback_'):
            saved = dict(self.solver._last_offset)
            try:
                answer = self.policy.fallback(request.mu, request.sigma, request.walking,
                                              'deadline missed', request.distribution)
            finally:
                self.solver._last_offset = saved
            return abs(answer.z_exp - recorded) <= TOLERANCE
        solution = self.replica.solve_with(request,
                                           self.solver.peek_curve(walking_key(request.walking)))
        if solution is None:
            return False
        if self.policy.all_falls(solution):
            return abs(request.mu - recorded) <= TOLERANCE
        return reproduces(solution, recorded)

    def _answer_immediate(self, request: Request, source: str) -> None:
        """Answer from the cache (the executor's look-up) or with the deadline fallback."""
        if source.startswith('fallback_'):
            answer = self.policy.fallback(request.mu, request.sigma, request.walking,
                                          'deadline missed', request.distribution)
            request.row.fallback = answer.z_exp
            self.replica.answer(request, answer.z_exp, 0.0, answer.source)
            return
        answer = self.policy.immediate(request.mu, request.sigma, request.walking,
                                       request.distribution)
        if answer is None:            # the node's cache held a curve the replica's lacks
            self.counts['events_unexplained'] += 1
            self.replica.answer(request, math.nan, 0.0, 'none')
            return
        self.replica.answer(request, answer.z_exp, 0.0, answer.source)

    def _answer_from(self, request: Request, solution, source: str) -> None:
        if solution == 'gait_falls':
            self.replica.answer(request, request.mu, 0.0, 'gait_falls')
            return
        answer = self.policy.from_solution(request.mu, request.walking, solution)
        self.replica.answer(request, answer.z_exp, 0.0, answer.source)
