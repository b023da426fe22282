"""Item 9: what ``~/markers`` costs per estimate: the node with markers on vs off.

The same cached estimates through a fresh node per block (``node_e2e.run_alternating``),
``node.markers`` true (every answer drawn: ``node.markers_max_rate`` 0) and false, in
alternating blocks so that both see the same machine load; a subscriber of the markers
in the probe, as RViz would be (its CPU is the probe's, not counted). The figure is the
node's CPU time per estimate (process CPU minus the probe's threads): CPU, not wall time,
so that waiting behind other processes on a shared machine does not count. Beside it,
the drawing alone (``markers.cpu_per_call``: building one MarkerArray).
"""

from __future__ import annotations

from ground_height_corrector.bench.common import log

TARGET_MS = 0.2          # [ms CPU] markers on minus off, per estimate
BLOCKS = 4               # alternating blocks per variant (quick: 2)
VARIANTS = {'markers_on': {'node.markers': True, 'node.markers_max_rate': 0.0},
            'markers_off': {'node.markers': False}}


def bench_markers(config, opts) -> dict:
    """Run item 9 (see the module docstring)."""
    from visualization_msgs.msg import MarkerArray

    from ground_height_corrector.bench.node_e2e import NodeBench, run_alternating
    from ground_height_corrector.model.params import NODE_NAME
    from ground_height_corrector.ros import markers as mk
    blocks = 2 if opts.quick else BLOCKS
    per_block = max(1, opts.estimates // blocks)
    drawn = []
    with NodeBench(config, opts) as bench:
        # Relative: the node's ~/markers in the bench's namespace.
        bench.probe.create_subscription(MarkerArray, f'{NODE_NAME}/markers',
                                        lambda msg: drawn.append(1), 10)
        merged = run_alternating(bench, VARIANTS, blocks, per_block, opts, 'cached',
                                 label='markers')
    log('  markers: the drawing alone')
    build_ms = 1e3 * mk.cpu_per_call(2000 if opts.quick else 20000)
    on = merged['markers_on']['node_cpu_per_estimate_ms']
    off = merged['markers_off']['node_cpu_per_estimate_ms']
    for variant in merged.values():
        variant.pop('latencies_ms', None)
        variant.pop('z_exp', None)
    return {'blocks': blocks, 'estimates': blocks * per_block, 'variants': merged,
            'on_ms': on, 'off_ms': off, 'cost_ms': on - off, 'build_ms': build_ms,
            'received': len(drawn), 'sent': blocks * (per_block + opts.node_warmup)}


def targets(result) -> list:
    """Return the (target, measured, met) row of item 9 (none if it did not run)."""
    if not (isinstance(result, dict) and 'cost_ms' in result):
        return []
    return [('RViz markers: node CPU per estimate with markers on minus off <= 0.2 ms',
             f"{result['cost_ms']:.3f} ms ({result['on_ms']:.3f} on, {result['off_ms']:.3f} "
             f"off; drawing alone {result['build_ms']:.3f} ms)",
             result['cost_ms'] <= TARGET_MS)]


def markdown(result) -> list[str]:
    """Lines of the report's item 9 section (none if it did not run)."""
    if not (isinstance(result, dict) and 'cost_ms' in result):
        return []
    rows = [f"| {name} | {v['node_cpu_per_estimate_ms']:.3f} | {v['cpu_per_estimate_ms']:.3f} "
            f"| {v['latency']['median']:.3f} |" for name, v in result['variants'].items()]
    return ['## Item 9: RViz markers on vs off', '',
            f"{result['estimates']} cached estimates per variant in {result['blocks']} "
            'alternating blocks (a fresh node each), single-threaded executor, a marker '
            'subscriber in the probe. CPU time, not wall time: the machine is shared.', '',
            '| variant | node CPU / estimate [ms] | process CPU / estimate [ms] | '
            'latency median [ms] |', '|---|---|---|---|', *rows, '',
            f"Markers cost {result['cost_ms']:.3f} ms CPU per estimate (target <= "
            f"{TARGET_MS} ms); building one MarkerArray alone {result['build_ms']:.3f} ms; "
            f"the probe received {result['received']} marker arrays for the "
            f"{result['sent']} estimates of the markers_on blocks (warm-up included).", '']
