"""The /diagnostics status of the node: its key-values, level and message (formatting only).

What is counted and timed lives in ``runtime.stats``; this module reads it.
"""

from __future__ import annotations

import math
from typing import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ground_height_corrector.ros.inputs import deadline_s
from ground_height_corrector.runtime.feedback import EVENTS as TOUCHDOWN_EVENTS
from ground_height_corrector.solver import RISK_FIELDS

STATUS_NAME = 'ground_height_corrector: solver'
INACTIVE_MESSAGE = 'inactive: estimates are not answered'
LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR}


# The last answer's predicted risk: diagnostics key per solver.RISK_FIELDS entry.
RISK_KEYS = tuple(f'last_{name}' for name in RISK_FIELDS)


def key_values(stats, solver, dispatcher, config, jit_failures: int = 0,
               feedback=None) -> dict:
    """Collect the key-values of the status from the node's parts (the keys are a contract).

    A value that is not defined (no answer with a K curve yet, no touchdown yet) is None,
    shown as ``none``.
    """
    counts = stats.snapshot()
    z_exp, offset, source = stats.last_answer
    walking = config.walking
    out = {
        'solve_ms_last': stats.solve_ms.last,
        'solve_ms_p50': stats.solve_ms.percentile(50),
        'solve_ms_p99': stats.solve_ms.percentile(99),
        'simulation_ms_last': stats.simulation_ms.last,
        'simulation_ms_p99': stats.simulation_ms.percentile(99),
        'simulations': counts['simulations'],
        'simulation_s_total': 1e-3 * stats.simulation_total_ms,
        'latency_ms_p50': stats.latency_ms.percentile(50),
        'latency_ms_p99': stats.latency_ms.percentile(99),
        'deadline_ms': 1e3 * deadline_s(config),
        'estimates': counts['estimates'],
        'published': counts['published'],
        'deadline_misses': counts['deadline_misses'],
        'fallbacks': counts['fallbacks'],
        'superseded': counts['superseded'],
        'late_results': counts['late_results'],
        'stamp_resets': counts['stamp_resets'],
        'inactive_estimates': counts.get('inactive_estimates', 0),
        'dropped_at_deactivate': counts.get('dropped_at_deactivate', 0),
        'rejected_total': sum(v for k, v in counts.items() if k.startswith('rejected.')),
    }
    out.update({k: v for k, v in counts.items() if k.startswith('rejected.')})
    out.update({k: v for k, v in counts.items() if k.startswith('passthrough.')})
    out.update({k: v for k, v in counts.items() if k.startswith(('fallback.', 'answers.'))})
    out['prediction'] = config.node.prediction
    out['robot_states'] = counts.get('robot_states', 0)
    out.update({k: v for k, v in counts.items() if k.startswith('state_fallback.')})
    out['plan_calm'] = solver.plan_calm if solver else 0
    out.update({k: v for k, v in counts.items() if k.startswith(('state_bridge.', 'markers_'))})
    out.update({
        'default_walking': counts['default_walking'],
        'walking_messages': counts['walking_messages'],
        'walking_updates': counts['walking_updates'],
        'walking': (f'step_length={walking.step_length} step_duration='
                    f'{walking.step_duration} swing_height={walking.swing_height} '
                    f'double_support_ratio={walking.double_support_ratio}'),
        'cache_hits': solver.cache_hits if solver else 0,
        'cache_misses': solver.cache_misses if solver else 0,
        'cache_extensions': solver.extensions if solver else 0,
        'table_gaits': solver.table.gaits if solver and solver.table else 0,
        'table_refines': counts['table_refines'],
        'last_z_exp_m': z_exp,
        'last_offset_m': offset,
        'last_source': source,
        'threads': solver.num_threads if solver else 0,
        'warm_up_s': dispatcher.warm_up_s if dispatcher else math.nan,
        'worker_alive': bool(dispatcher is not None and dispatcher.worker_alive),
        'worker_faults': counts['worker_faults'],
        'worker_restarts': counts['worker_restarts'],
        'last_fault': stats.last_fault or 'none',
        'callback_errors': counts['callback_errors'],
        'non_finite_results': counts['non_finite_results'],
        'gait_falls': counts['gait_falls'],
        'numba_cache_failures': jit_failures,
    })
    risk = stats.last_risk
    out.update(zip(RISK_KEYS, risk if risk is not None else (None,) * len(RISK_KEYS)))
    if feedback is not None:
        out.update({key: counts.get(key, 0) for key in TOUCHDOWN_EVENTS})
        out.update(feedback.values())
    return out


def level_since(delta: Mapping[str, int], worker_ok: bool) -> tuple[str, str]:
    """Level and message from the counts added since the previous report."""
    return level_of(worker_ok=worker_ok,
                    faults=delta['worker_faults'] + delta['callback_errors'],
                    deadline_misses=delta['deadline_misses'],
                    rejected=sum(v for k, v in delta.items() if k.startswith('rejected.')),
                    fallbacks=delta['fallbacks'], gait_falls=delta['gait_falls'])


def fmt(value) -> str:
    """Format a diagnostics value: integers plain, floats with 6 significant digits."""
    if value is None:
        return 'none'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return 'nan' if math.isnan(value) else f'{value:.6g}'
    return str(value)


def status_array(stamp, level: str, message: str, values: Mapping[str, object],
                 hardware_id: str = '') -> DiagnosticArray:
    """Build the DiagnosticArray holding the node's one status."""
    status = DiagnosticStatus(level=LEVELS[level], name=STATUS_NAME, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=key, value=fmt(value)) for key, value in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def level_of(*, worker_ok: bool, faults: int, deadline_misses: int, rejected: int,
             fallbacks: int, gait_falls: int = 0) -> tuple[str, str]:
    """Level and message from what changed since the previous report.

    ERROR: the worker faulted or is not running. WARN: a deadline was missed, a
    fallback published, an input rejected, or μ published because the model falls
    with the walking parameters. OK otherwise.
    """
    if not worker_ok:
        # A report that falls between a fault and the worker's restart still names
        # the fault: the counts since the last report are not shown again.
        after = f' after {faults} solver worker fault(s)' if faults else ''
        return 'ERROR', 'solver worker not running' + after
    if faults:
        return 'ERROR', f'{faults} solver worker fault(s) since the last report'
    problems = []
    if deadline_misses:
        problems.append(f'{deadline_misses} deadline miss(es)')
    if fallbacks > deadline_misses:
        problems.append(f'{fallbacks} fallback(s)')
    if rejected:
        problems.append(f'{rejected} rejected input(s)')
    if gait_falls:
        problems.append(f'{gait_falls} answer(s) μ: the model falls with the walking '
                        'parameters')
    if problems:
        return 'WARN', ', '.join(problems) + ' since the last report'
    return 'OK', 'ok'
