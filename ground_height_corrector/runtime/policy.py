"""The answer policy: which height an estimate gets, and what that is counted and warned as.

In order: a K curve cached for the walking parameters (one eq.-5 optimisation); the
K table's interpolated curve if the gait lies inside the solver's table (source
``table``; the dispatcher then refines it with the exact solve when the worker is
free, for the cache, see runtime/dispatch.py); μ if
the model is known to fall on flat ground with them, or if every simulated run of
their curve falls (K is the fall penalty everywhere, so its argmin means nothing);
at a deadline or a fault the solver's fallback chain (cached curve, μ + the last
offset for these walking parameters, μ); and never a non-finite height. Pure: the
solver is the only collaborator, nothing is logged or published here.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import threading

import numpy as np

from ground_height_corrector.model.params import WALKING_FIELDS
from ground_height_corrector.solver import RISK_FIELDS, walking_key

# What building a Scenario (the pattern and the flat-ground periodic gait) raises when the
# model cannot walk the walking parameters at all; see AnswerPolicy.gait_falls.
GAIT_ERRORS = (RuntimeError, ArithmeticError, np.linalg.LinAlgError)


@dataclasses.dataclass(frozen=True)
class Answer:
    """The one answer of an estimate, and how it is counted and reported.

    ``source`` is the ``answers.<source>`` key of the diagnostics; ``fallback`` the
    ``fallback.<source>`` key if this is a fallback; ``gait_falls`` marks μ answered
    because the model falls; ``warning`` is (key, message) of a rate-limited warning;
    ``risk`` the model's prediction for it (``solver.RISK_FIELDS`` in that order), None
    when no K curve gave the height; ``swing_height`` the swing height chosen with it
    (``solver.swing_heights``), NaN when none was.
    """

    z_exp: float
    offset: float
    source: str
    compute_ms: float | None
    fallback: str | None = None
    gait_falls: bool = False
    warning: tuple[str, str] | None = None
    risk: tuple[float, float, float, float] | None = None
    swing_height: float = math.nan      # recommended swing height [m] (NaN: none chosen)


def risk_of(solution) -> tuple[float, float, float, float] | None:
    """Return the solution's predicted risk (RISK_FIELDS), None if it had no K curve."""
    risk = tuple(float(getattr(solution, name)) for name in RISK_FIELDS)
    return risk if all(math.isfinite(v) for v in risk) else None


def walking_text(walking) -> str:
    """Describe walking parameters in a short text for a warning."""
    return ', '.join(f'{f} {getattr(walking, f)}' for f in WALKING_FIELDS)


class AnswerPolicy:
    """Answers from a :class:`~ground_height_corrector.solver.Solver` (or a stand-in).

    Uses ``solver.solve_cached``, ``solver.solve_table``, ``solver.fallback``,
    ``solver.scenario``,
    ``solver.cache_size`` and ``solver.config.indicator.fall_penalty``.
    Walking parameters the model falls with are remembered (as many as the K-curve
    cache holds) and answered with μ at once from then on.
    """

    def __init__(self, solver):
        self.solver = solver
        self._lock = threading.Lock()
        self._falling: collections.OrderedDict[tuple, str] = collections.OrderedDict()

    # -- falling gaits ------------------------------------------------------------------
    def known_falls(self, walking) -> str | None:
        """Why the model cannot walk ``walking``, if that is known already."""
        with self._lock:
            return self._falling.get(walking_key(walking))

    def gait_falls(self, walking) -> str | None:
        """Why the model cannot walk ``walking`` at all, or None (may build a Scenario).

        Building the Scenario finds the flat-ground periodic gait; if there is none, every
        run falls and no K curve exists. That is a property of the parameters, not a
        fault of the worker. The Scenario is cached by the solver for the solve.
        """
        known = self.known_falls(walking)
        if known is not None:
            return known
        try:
            self.solver.scenario(walking)
        except GAIT_ERRORS as exc:
            reason = f'{type(exc).__name__}: {exc}'
            with self._lock:
                self._falling[walking_key(walking)] = reason
                while len(self._falling) > self.solver.cache_size:
                    self._falling.popitem(last=False)
            return reason
        return None

    def all_falls(self, solution) -> bool:
        """Tell whether every simulated run of the answer's K curve fell."""
        curve = getattr(solution, 'curve', None)
        return curve is not None and bool(
            np.all(curve.k >= self.solver.config.indicator.fall_penalty)
            or np.all(curve.falls))

    # -- answers ------------------------------------------------------------------------
    @staticmethod
    def passthrough(mu: float) -> Answer:
        """μ unchanged: the estimate has no usable σ (the input check says why)."""
        return Answer(mu, 0.0, 'passthrough', None)

    @staticmethod
    def falls_answer(mu: float, walking, reason: str, compute_ms: float | None) -> Answer:
        """μ: the flat-ground gait itself falls for these walking parameters."""
        return Answer(mu, 0.0, 'gait_falls', compute_ms, gait_falls=True, warning=(
            'gait_falls', f'the model falls on flat ground with the walking parameters '
            f'({walking_text(walking)}): {reason}; publishing μ unchanged'))

    def immediate(self, mu: float, sigma: float, walking, distribution=None) -> Answer | None:
        """Return the answer needing no simulation (cache, table), or None: the worker solves.

        The K table has no learned p: a corrected ``distribution`` is answered from the
        cache or solved.
        """
        falls = self.known_falls(walking)
        if falls is not None:
            return self.falls_answer(mu, walking, falls, 0.0)
        solution = self.solver.solve_cached(mu, sigma, walking, distribution=distribution)
        if solution is None and distribution is None:
            solution = self.solver.solve_table(mu, sigma, walking)
        return None if solution is None else self.from_solution(mu, walking, solution)

    def from_solution(self, mu: float, walking, solution) -> Answer:
        """Turn a solver result (cached or solved by the worker) into the answer."""
        if solution.source == 'gait_falls':
            return self.falls_answer(mu, walking, self.known_falls(walking) or 'falls',
                                     solution.compute_ms)
        if self.all_falls(solution):
            return Answer(mu, 0.0, 'all_falls', solution.compute_ms, gait_falls=True, warning=(
                'all_falls', 'every simulated run falls with the walking parameters '
                f'({walking_text(walking)}; K is the fall penalty on the whole grid): '
                'publishing μ unchanged'))
        return Answer(solution.z_exp, solution.offset, solution.source, solution.compute_ms,
                      risk=risk_of(solution), swing_height=float(solution.swing_height))

    def fallback(self, mu: float, sigma: float, walking, why: str,
                 distribution=None) -> Answer:
        """Return the best answer without simulating (at a deadline or after a fault)."""
        solution = self.solver.fallback(mu, sigma, walking, distribution=distribution)
        if self.all_falls(solution):
            return self.last_resort(mu, sigma, why, solution.compute_ms)
        return dataclasses.replace(
            self._fallback(solution.z_exp, solution.offset, solution.source,
                           solution.compute_ms, mu, sigma, why), risk=risk_of(solution),
            swing_height=float(solution.swing_height))

    def last_resort(self, mu: float, sigma: float, why: str,
                    compute_ms: float | None = None) -> Answer:
        """μ as the fallback (nothing better is known, or the fallback itself failed)."""
        return self._fallback(mu, 0.0, 'mu', compute_ms, mu, sigma, why)

    @staticmethod
    def _fallback(z_exp, offset, source, compute_ms, mu, sigma, why) -> Answer:
        return Answer(z_exp, offset, f'fallback_{source}', compute_ms, fallback=source,
                      warning=(f'fallback.{why}', f'{why}: published the fallback ({source}) '
                               f'for the estimate μ = {mu:.4f} m, σ = {sigma:.4f} m'))

    @staticmethod
    def guard(mu: float, answer: Answer) -> tuple[Answer, str | None]:
        """Never a non-finite height: (the answer or μ instead, why it was replaced)."""
        if math.isfinite(answer.z_exp):
            return answer, None
        return (dataclasses.replace(answer, z_exp=mu, offset=0.0, source='mu'),
                f'non-finite corrected height from {answer.source}; publishing μ unchanged')
