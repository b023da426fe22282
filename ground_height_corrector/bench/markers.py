"""Item 10: what ``~/markers`` costs per estimate: the node with markers on vs off.

The same cached estimates through a fresh node per block (``NodeBench.run``),
``node.markers`` true (every answer drawn: ``node.markers_max_rate`` 0) and false, in
alternating blocks so that both see the same machine load (the order reversed every other
block); a subscriber of the markers in the probe, as RViz would be. The figure is the
node's CPU time per estimate (process CPU minus the probe's executor threads; the probe's
DDS threads receiving the markers still count, so it errs high): CPU, not wall time, so
that waiting behind other processes on a shared machine does not count. Its noise on a
shared machine is of the size of the cost, so the cost is the median over the blocks of
each block's on − off difference, reported with their range. Beside it,
the drawing alone (``marker_wire.cpu_per_call``: one answer's specs and bytes, as the node
makes them; ``markers.cpu_per_call``: the same as message objects).
"""

from __future__ import annotations

from ground_height_corrector.bench.common import log

TARGET_MS = 0.2          # [ms CPU] markers on minus off, per estimate
BLOCKS = 8               # alternating blocks per variant (quick: 2)
ESTIMATES = 800          # measured estimates per variant at least (quick: --estimates)
VARIANTS = {'markers_on': {'node.markers': True, 'node.markers_max_rate': 0.0},
            'markers_off': {'node.markers': False}}


def bench_markers(config, opts) -> dict:
    """Run item 10 (see the module docstring)."""
    from visualization_msgs.msg import MarkerArray

    import numpy as np

    from ground_height_corrector.bench.node_e2e import Blocked, merge_blocks, NodeBench
    from ground_height_corrector.model.params import NODE_NAME
    from ground_height_corrector.ros import markers as mk
    blocks = 2 if opts.quick else BLOCKS
    # At least ESTIMATES per variant (the default --estimates is too few for this noise).
    per_block = max(1, max(opts.estimates, 0 if opts.quick else ESTIMATES) // blocks)
    drawn = []
    parts = {name: [] for name in VARIANTS}
    with NodeBench(config, opts) as bench:
        # Relative: the node's ~/markers in the bench's namespace.
        bench.probe.create_subscription(MarkerArray, f'{NODE_NAME}/markers',
                                        lambda msg: drawn.append(1), 10)
        for block in range(blocks):
            for name in list(VARIANTS)[::1 if block % 2 == 0 else -1]:
                log(f'  markers: block {block + 1}/{blocks}, {name}')
                parts[name].append(bench.run('single', 'cached', None, VARIANTS[name],
                                             Blocked(opts, per_block)))
    log('  markers: the drawing alone')
    from ground_height_corrector.ros import marker_wire
    # What the node does per answer: the specs and their bytes (the message path's
    # building beside it, for a layout the wire cannot write).
    build_ms = 1e3 * marker_wire.cpu_per_call(2000 if opts.quick else 20000)
    message_ms = 1e3 * mk.cpu_per_call(2000 if opts.quick else 20000, pool=True)

    def per_estimate(part):
        return 1e3 * part['node_cpu_s'] / max(1, part['latency']['n'])
    differences = [per_estimate(a) - per_estimate(b)
                   for a, b in zip(parts['markers_on'], parts['markers_off'])]
    merged = {name: merge_blocks(p) for name, p in parts.items()}
    on_counts = merged['markers_on']['counters']
    # Inside the node: the thread CPU of the markers' own code per marker array sent.
    inside_ms = 1e-3 * on_counts.get('markers_cpu_us', 0) / max(
        1, on_counts.get('markers_published', 0))
    for variant in merged.values():
        variant.pop('latencies_ms', None)
        variant.pop('z_exp', None)
    return {'blocks': blocks, 'estimates': blocks * per_block, 'variants': merged,
            'on_ms': merged['markers_on']['node_cpu_per_estimate_ms'],
            'off_ms': merged['markers_off']['node_cpu_per_estimate_ms'],
            'cost_ms': float(np.median(differences)), 'block_costs_ms': differences,
            'build_ms': build_ms, 'message_ms': message_ms, 'inside_ms': inside_ms,
            'published': on_counts.get('markers_published', 0), 'received': len(drawn),
            'sent': blocks * (per_block + opts.node_warmup)}


def targets(result) -> list:
    """Return the (target, measured, met) row of item 10 (none if it did not run)."""
    if not (isinstance(result, dict) and 'cost_ms' in result):
        return []
    costs = result['block_costs_ms']
    return [('RViz markers: node CPU per estimate with markers on minus off <= 0.2 ms '
             '(median over blocks)',
             f"{result['cost_ms']:.3f} ms (blocks {min(costs):.3f} … {max(costs):.3f}; pooled "
             f"{result['on_ms']:.3f} on, {result['off_ms']:.3f} off; inside the node "
             f"{result['inside_ms']:.3f} ms, drawing alone {result['build_ms']:.3f} ms)",
             result['cost_ms'] <= TARGET_MS)]


def markdown(result) -> list[str]:
    """Lines of the report's item 10 section (none if it did not run)."""
    if not (isinstance(result, dict) and 'cost_ms' in result):
        return []
    blocks = ', '.join(f'{c:.3f}' for c in result['block_costs_ms'])
    rows = [f"| {name} | {v['node_cpu_per_estimate_ms']:.3f} | {v['cpu_per_estimate_ms']:.3f} "
            f"| {v['latency']['median']:.3f} |" for name, v in result['variants'].items()]
    return ['## Item 10: RViz markers on vs off', '',
            f"{result['estimates']} cached estimates per variant in {result['blocks']} "
            'alternating blocks (a fresh node each), single-threaded executor, a marker '
            'subscriber in the probe. CPU time, not wall time: the machine is shared.', '',
            '| variant | node CPU / estimate [ms] | process CPU / estimate [ms] | '
            'latency median [ms] |', '|---|---|---|---|', *rows, '',
            f"Markers cost {result['cost_ms']:.3f} ms CPU per estimate, the median of the "
            f"blocks' on − off differences ({blocks}; target <= {TARGET_MS} ms); one "
            f"answer's markers alone, specs and bytes as the node makes them, "
            f"{result['build_ms']:.3f} ms (as message objects "
            f"{result['message_ms']:.3f} ms); the markers' own code "
            f"inside the node (thread CPU of drawing and publishing, ``markers_cpu_us``) "
            f"{result['inside_ms']:.3f} ms per array; "
            f"the probe received {result['received']} marker arrays for the "
            f"{result['sent']} estimates of the markers_on blocks (warm-up included).", '']
