"""What the replay keeps per accepted estimate (Row) and for the whole run (ReplayResult).

Also the one comparison every part of the replay shares: a recorded answer matches a
replayed one within TOLERANCE.
"""

from __future__ import annotations

import collections
import dataclasses
import math

TOLERANCE = 1e-9            # [m] a recorded answer this close to the replayed one matches


@dataclasses.dataclass
class Row:
    """One accepted estimate: what the node answered, what the replay answers."""

    stamp_ns: int
    frame_id: str
    mu: float
    sigma: float
    z_exp: float                       # replayed answer
    offset: float
    source: str                        # how the replay obtained it (the node's source names)
    fallback: float                    # what the deadline fallback would have published
    recorded: float = math.nan         # the node's recorded answer, if any
    touchdown: float = math.nan
    planned_mu: float = math.nan       # μ + b the node planned with (NaN: μ itself)
    planned_sigma: float = math.nan    # c σ
    planned_checked: bool = False      # compared with the node's (μ, σ) in its events
    recorded_source: str = ''          # the source of the node's answer (its events)
    # 'match', 'fallback' (the recorded answer is the deadline fallback), 'differs',
    # 'superseded' (answered by the node, superseded in the replay), 'unanswered'
    status: str = 'unanswered'

    @property
    def key(self) -> tuple[int, str]:
        """Pairing key: header stamp [ns] and frame id."""
        return self.stamp_ns, self.frame_id

    @property
    def timing_dependent(self) -> bool:
        """Tell whether the recorded answer was a deadline fallback (by its source or value)."""
        return self.recorded_source.startswith('fallback_') or self.status == 'fallback'

    @property
    def residual(self) -> float:
        """Sensor error at this foothold, z_touch − μ [m] (NaN without a touchdown)."""
        return self.touchdown - self.mu

    def classify(self) -> None:
        """Compare the recorded answer with the replayed one and the fallback."""
        if math.isnan(self.recorded):
            self.status = 'unanswered'
        elif math.isnan(self.z_exp):
            self.status = 'superseded'
        elif abs(self.recorded - self.z_exp) <= TOLERANCE:
            self.status = 'match'
        elif abs(self.recorded - self.fallback) <= TOLERANCE:
            self.status = 'fallback'
        else:
            self.status = 'differs'


def reproduces(solution, recorded: float) -> bool:
    return solution is not None and abs(solution.z_exp - recorded) <= TOLERANCE


@dataclasses.dataclass
class ReplayResult:
    """Everything the summary, the CSV and the plot show."""

    rows: list
    counts: collections.Counter
    topics: dict                       # role -> topic name, or None if not in the bag
    unpaired_answers: int
    unpaired_touchdowns: int
    warm_up_s: float
    seconds: float

    def by_status(self) -> collections.Counter:
        """Rows per status."""
        return collections.Counter(r.status for r in self.rows)

    def reproduction(self) -> dict:
        """Return the reproduction figures: answers, deadline fallbacks, the rest, matches.

        A deadline fallback is timing-dependent (the deadline passed before the solve
        ended, which depends on the machine's load, not on the inputs): with the node's
        solver events its value is replayed too, but it is left out of the ratio, as are
        the fallbacks recognised by their value in a bag without events.
        """
        answered = [r for r in self.rows if r.status != 'unanswered']
        fallbacks = [r for r in answered if r.timing_dependent]
        others = [r for r in answered if not r.timing_dependent]
        reproduced = [r for r in others if r.status == 'match']
        return {'answered': len(answered), 'fallbacks': len(fallbacks),
                'fallbacks_reproduced': sum(r.status == 'match' for r in fallbacks),
                'considered': len(others), 'reproduced': len(reproduced),
                'ratio': len(reproduced) / len(others) if others else math.nan}
