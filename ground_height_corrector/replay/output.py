"""The replay's text outputs: the CSV, the sensor-error figures and the printed summary."""

from __future__ import annotations

import collections
import csv
import math

import numpy as np

from ground_height_corrector.replay.rows import ReplayResult, TOLERANCE

CSV_COLUMNS = ('stamp', 'frame_id', 'mu', 'sigma', 'recorded_z', 'replayed_z', 'offset',
               'difference', 'source', 'status', 'touchdown_z', 'residual',
               'normalised_residual', 'planned_mu', 'planned_sigma', 'recorded_source')


def _cell(value: float) -> str:
    return '' if value is None or math.isnan(value) else repr(float(value))


def write_csv(result: ReplayResult, path: str) -> None:
    """One line per accepted estimate (columns: CSV_COLUMNS; heights in m, stamp in s)."""
    with open(path, 'w', newline='') as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for r in result.rows:
            sec, nsec = divmod(r.stamp_ns, 1_000_000_000)
            normalised = r.residual / r.sigma if r.sigma > 0 else math.nan
            writer.writerow([f'{sec}.{nsec:09d}', r.frame_id, _cell(r.mu), _cell(r.sigma),
                             _cell(r.recorded), _cell(r.z_exp), _cell(r.offset),
                             _cell(r.recorded - r.z_exp), r.source, r.status,
                             _cell(r.touchdown), _cell(r.residual), _cell(normalised),
                             _cell(r.planned_mu), _cell(r.planned_sigma), r.recorded_source])


def sensor_error(rows) -> dict | None:
    """Bias and scale of the sensor error from touchdowns (None without any)."""
    paired = [r for r in rows if not math.isnan(r.touchdown) and r.sigma > 0]
    if not paired:
        return None
    e = np.array([r.residual for r in paired])
    sigma = np.array([r.sigma for r in paired])
    n = e.size
    bias = float(np.mean(e))
    normalised = (e - bias) / sigma
    robust = (e - np.median(e)) / sigma
    return {
        'n': n,
        'bias': bias,
        'bias_ci95': 1.96 * float(np.std(e, ddof=1)) / math.sqrt(n) if n > 1 else math.nan,
        'median': float(np.median(e)),
        'scale': float(np.std(normalised, ddof=1)) if n > 1 else math.nan,
        'scale_robust': 1.4826 * float(np.median(np.abs(robust - np.median(robust)))),
    }


def summary_lines(result: ReplayResult, limit: int = 10) -> list[str]:
    """Return the printed summary: counts, reproduction, differences, sensor error."""
    c = result.counts
    rows = result.rows
    status = result.by_status()
    rejected = {k.split('.', 1)[1]: v for k, v in c.items() if k.startswith('rejected.')}
    lines = [f'estimates: {c["estimates"]} on {result.topics["estimates"]}, {len(rows)} '
             f'accepted' + (f', rejected {dict(sorted(rejected.items()))}' if rejected else '')
             + (f', {c["stamp_resets"]} stamp resets' if c['stamp_resets'] else '')]
    if result.topics['walking'] is None:
        lines.append('walking parameters: none recorded; the configured ones were used')
    else:
        lines.append(f'walking parameters: {c["walking_messages"]} messages on '
                     f'{result.topics["walking"]}, {c["walking_updates"]} changes applied')
    sources = collections.Counter(r.source for r in rows)
    lines.append('replayed answers by source: ' + ', '.join(
        f'{k} {v}' for k, v in sources.most_common()))
    if result.topics['corrected'] is None:
        lines.append('recorded answers: none in the bag; nothing to compare')
    else:
        answered = len(rows) - status['unanswered']
        matched = [abs(r.recorded - r.z_exp) for r in rows if r.status == 'match']
        lines.append(
            f'recorded answers on {result.topics["corrected"]}: {answered} paired with an '
            f'estimate (by header stamp and frame), {result.unpaired_answers} unpaired; '
            f'{status["match"]} reproduced within {TOLERANCE:g} m'
            + (f' (max |difference| {max(matched):.2g} m)' if matched else '')
            + (f' ({c["resynchronised"]} after taking the node\'s cache to have held an '
               'earlier curve)' if c['resynchronised'] else '')
            + f', {status["fallback"]} equal the deadline fallback instead of the full '
            f'answer, {status["differs"]} differ, {status["superseded"]} superseded in the '
            f'replay; {status["unanswered"]} estimates without a recorded answer')
        if result.topics.get('events'):
            lines.append(
                f'order of the solves: from the node\'s solver events on '
                f'{result.topics["events"]}'
                + (f' ({c["early_commits"]} look-ups that saw a curve before its solve was '
                   'reported, ' if c['early_commits'] else ' (')
                + f'{c["stale_lookups"]} that saw the curve a solve reported just before '
                f'replaced); the sensor model\'s replayed p equals the node\'s for '
                f'{c["planned_checked"] - c["sensor_model_differs"]} of '
                f'{c["planned_checked"]} estimates'
                + (f', {c["events_unexplained"]} answers the replayed cache cannot give'
                   if c['events_unexplained'] else ''))
        else:
            lines.append('order of the solves: inferred from the recorded answers (no solver '
                         'events in the bag, or --ignore-events)')
        figures = result.reproduction()
        lines.append(
            f'reproduced: {figures["reproduced"]} of {figures["considered"]} answers that were '
            f'not deadline fallbacks ({100 * figures["ratio"]:.1f} %) within {TOLERANCE:g} m; '
            f'{figures["fallbacks"]} timing-dependent (fallback at a deadline), '
            f'{figures["fallbacks_reproduced"]} of them reproduced too, not counted')
        differing = [r for r in rows if r.status == 'differs']
        for r in differing[:limit]:
            lines.append(f'  differs: stamp {r.stamp_ns * 1e-9:.9f} s, μ {r.mu:+.6f} m, '
                         f'σ {r.sigma:.6f} m: recorded {r.recorded:+.9f} m, replayed '
                         f'{r.z_exp:+.9f} m ({r.source}), difference '
                         f'{r.recorded - r.z_exp:+.3g} m')
        if len(differing) > limit:
            lines.append(f'  ... and {len(differing) - limit} more (see the CSV)')
    error = sensor_error(rows)
    if error is None:
        where = result.topics['touchdowns'] or 'touchdown (not in the bag)'
        lines.append(f'touchdowns: none paired on {where}; no sensor error statistics')
    else:
        lines.append(
            f'sensor error from {error["n"]} touchdowns (z_touch − μ): bias '
            f'{1e3 * error["bias"]:+.2f} mm (95 % CI ±{1e3 * error["bias_ci95"]:.2f}), median '
            f'{1e3 * error["median"]:+.2f} mm; scale of normalised residuals (e − bias)/σ '
            f'{error["scale"]:.3f} (robust {error["scale_robust"]:.3f}; 1 = σ as claimed)'
            + (f'; {result.unpaired_touchdowns} touchdowns unpaired'
               if result.unpaired_touchdowns else ''))
    return lines
