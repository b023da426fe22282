"""Offline replay of a recorded bag through the solver, with the node's decisions, no DDS.

``ground-height-corrector replay FILE.mcap`` feeds the recorded surface estimates and
walking parameters, in log-time order, through :class:`NodeReplica`: the same input
checks (``ros.inputs``), the same parameter validation, the same warm-up curve and the
same order of cache look-up, full solve and grid extension as the node. The solver is
deterministic given the order in which solves start and finish; that order depends on
timing (the node's worker runs beside its executor), which a bag shows only through
the recorded answers, so :class:`NodeReplica` infers it from them. An answer the node
published at its deadline (the fallback: the cached curve, else μ plus the last
offset, else μ) is recognised by comparing the recorded answer with that fallback.
Recorded answers are paired with estimates by header stamp and frame id (the node
copies the estimate's header).

Touchdowns (``geometry_msgs/PointStamped``, ``point.z`` = measured ground height,
``header.stamp`` and ``frame_id`` = those of the estimate the foothold was planned
from) give the sensor's error as the log shows it: e = z_touch − μ, its bias, and the
scale of the normalised residuals (e − bias)/σ (1 for a sensor whose σ is right).

The package, one module per job: ``bag`` (topics, events and status in a bag),
``config`` (which parameters to replay with), ``rows`` (per-estimate rows and the
result), ``replica`` (the node's decisions, timing inferred from the answers),
``events`` (the node's recorded order of solves applied), ``run`` (``replay``),
``output`` (CSV, sensor error, summary), ``plotting`` (the figure) and ``cli``.
Imports run one way, in that order; everything callers used is re-exported here.
"""

from ground_height_corrector.replay.bag import (  # noqa: F401
    DIAGNOSTICS_TYPE, ESTIMATE_TYPE, EVENTS_TOPIC, TOUCHDOWN_TYPE, WALKING_TYPE)
from ground_height_corrector.replay.cli import add_arguments, EXIT_TRUNCATED, main  # noqa: F401
from ground_height_corrector.replay.config import (  # noqa: F401
    choose_config, config_differences, recorded_config)
from ground_height_corrector.replay.events import SolverEvents, STALE  # noqa: F401
from ground_height_corrector.replay.output import (  # noqa: F401
    CSV_COLUMNS, sensor_error, summary_lines, write_csv)
from ground_height_corrector.replay.plotting import plot  # noqa: F401
from ground_height_corrector.replay.replica import HISTORY, NodeReplica  # noqa: F401
from ground_height_corrector.replay.rows import ReplayResult, Row, TOLERANCE  # noqa: F401
from ground_height_corrector.replay.run import replay  # noqa: F401
