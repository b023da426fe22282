"""From a perceived height (μ, σ) to the height to plan with: the solver and its answers.

``Solver`` (``facade``) is the one entry point; ``curves`` caches K, and each answer
path has its own module: ``periodic`` (eq. 5), ``look_ahead`` (from the robot's state),
``table_answer`` (from a K table), with ``swing_choice`` for the swing apex.
"""

from ground_height_corrector.solver.curves import CurveCache, KCurve, walking_key
from ground_height_corrector.solver.facade import cost_curve, Solver
from ground_height_corrector.solver.solution import RISK_FIELDS, Solution

__all__ = ['cost_curve', 'CurveCache', 'KCurve', 'RISK_FIELDS', 'Solution', 'Solver',
           'walking_key']
