"""``ground-height-corrector calibrate``: fit the reduced model to the robot it stands for.

The corrector plans with the three-mass model's K curve; this fits that model's
calibration terms (``calibration.*`` in the params file, derivations in
model/dynamics.py) so that its φ_max(z_real), φ_min(z_real) and both fall cliffs
match a reference robot: the package's multibody biped (``--reference mujoco``,
the ``validate`` scenario) or a user's own CSV (the columns ``analyze`` writes).

Fitted, and why (the multibody validation measured each gap):

* ``torque_limit_scale`` κ: a real foot delivers less stabiliser moment than the
  point-foot model's full half sole (ankle height × shear, tipping over the edge);
  it sets the late-contact margin (the LC tilt cliff) and both slopes.
* ``slip_moment_arm`` c_s: the friction of a foot that lands while still moving
  forward, missing from the vertical point contacts; it steepens the early-contact
  branch (and lowers φ_min of normal walking, where every foot lands a little early).
* ``toe_clearance`` c_t: the real toe reaches the plate edge lower than the point
  foot's mid swing; it places the EC toe-stub cliff.
* ``roll_over_impulse`` Λ_r: a real foot rolls over its edge once the stabiliser
  has asked for more moment than the sole carries for long enough; the point foot
  never does, so without it a lower κ is the only way to bring the LC cliff in,
  and κ bends the whole LC branch with it. With Λ_r the cliff and the slope are
  fitted apart.
* ``load_limit`` λ (only with ``--terms``): the soles carry at most λ (sole/2) ΣF,
  less than the weight limit while a stance foot unloads in a late contact; the
  multibody's foot controller caps each foot's share this way.

Robot properties (masses, inertia, sole, contact, stabiliser gains) are not
fitted: they are what the multibody validation shares with the reduced model.

The objective, in normalised units, sums (a) the φ_max and φ_min residuals at the
reference points where neither model falls (scale 5 mrad, the group weighted as
one term per point over the root of the point count), (b) the cliff errors
(scale 1 mm; where the reference does not fall on a side, only a model cliff
inside its stable range is penalised), (c) the log of the EC and LC slope ratios
(scale 5 %) and (d) the eq.-5 offsets against the reference's own, σ = 5/10/20 mm
(scale 0.25 mm). (a) alone is dominated by the few points next to the cliffs,
where no three-mass curve follows the multibody's; (c) and (d) weigh what the
corrector uses: how fast K grows on each side, and the answer eq. 5 gives. A
coarse grid start, then Nelder–Mead (scipy.optimize) in coordinates scaled to the
bounds; every evaluation is one numba batch per step length.

Outputs, written to a temporary directory and moved into place only when the fit
converged: calibrated.yaml (a complete params file, ROS params-file format),
report.md, calibration.png, reference.csv (the reference used) and fit.json.

The package, one module per job, imports running one way in this order: ``terms``
(what can be fitted), ``reference`` (the reference: CSV, multibody, checks),
``model`` (the model's curves, residuals, objective, figures of merit), ``fitting``
(the fit), ``report`` (params file, report.md), ``plotting`` (the figure) and ``cli``.
Everything callers used is re-exported here.
"""

from ground_height_corrector.calibrate.cli import add_arguments, main  # noqa: F401
from ground_height_corrector.calibrate.fitting import COARSE, fit, FitResult  # noqa: F401
from ground_height_corrector.calibrate.model import (  # noqa: F401
    CLIFF_MARGIN, CLIFF_SCALE, CLIFF_STEP, comparison, figures_of_merit, Model, ModelCurves,
    objective, OFFSET_SCALE, PHI_SCALE, residuals, rms, SIGMAS, SLOPE_SCALE)
from ground_height_corrector.calibrate.plotting import plot  # noqa: F401
from ground_height_corrector.calibrate.reference import (  # noqa: F401
    Branch, CalibrationError, check_reference, cliffs, MIN_SIDE_POINTS, mujoco_reference,
    read_reference_csv, Reference, REQUIRED_COLUMNS, write_reference_csv)
from ground_height_corrector.calibrate.report import (  # noqa: F401
    report_table, TERM_MEANINGS, write_params, write_report)
from ground_height_corrector.calibrate.terms import (  # noqa: F401
    BOUNDS, FITTABLE, FITTED, OPT_IN)
