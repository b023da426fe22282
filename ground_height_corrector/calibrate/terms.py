"""Which calibration terms the fit can use, their search bounds and the default set."""

# Terms the fit can use and their search bounds (inside the schema's ranges).
BOUNDS = {
    'torque_limit_scale': (0.3, 1.5),
    'slip_moment_arm': (-0.1, 0.3),
    'toe_clearance': (-0.02, 0.03),
    'roll_over_impulse': (20.0, 500.0),
    'load_limit': (0.3, 1.2),
}
FITTABLE = tuple(BOUNDS)
# Fitted only when --terms names them. The load cap: against the multibody it lowers the
# φ residual of a fit over several step lengths but does not make the s = 0.35 m fit
# carry over to other step lengths (doc/calibration/load_limit.txt).
OPT_IN = ('load_limit',)
FITTED = tuple(k for k in FITTABLE if k not in OPT_IN)     # the default --terms
