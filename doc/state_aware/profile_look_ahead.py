"""Where the look-ahead's time goes: per-stage timers and cProfile, on the worker's path.

One process, 2 threads. The answer timed is ``Solver.solve_from_state_plan`` with
``solver.swing_heights`` 0.03, 0.04, 0.05, 0.06 m on a risky state (σ = 20 mm, the
orbit's state at phase 0 pitched by N(0, 0.03) rad, pitch rate N(0, 0.2) rad/s, level
plans), the node's configuration otherwise (risk gate on). Stages are timed by
wrapping the functions the answer calls (a stage absent from the code is skipped);
"rest" is the answer's wall time less the stages. Then cProfile over the same
answers, the top functions by own time (a numba kernel counts as one call).

    python doc/state_aware/profile_look_ahead.py --repeat 200
"""

from __future__ import annotations

import argparse
import cProfile
import collections
import dataclasses
import io
import pstats
import sys
import time

import numpy as np

HEIGHTS = (0.03, 0.04, 0.05, 0.06)

# (label, module path, attribute path): the stages, innermost last. Each is timed on its
# own (a stage's time includes the stages it calls; the table says which nest).
STAGES = (
    ('solve (the answer)', 'ground_height_corrector.solver.look_ahead', 'LookAhead.solve'),
    ('validate_state', 'ground_height_corrector.solver.look_ahead', 'LookAhead.validate_state'),
    ('error nodes', 'ground_height_corrector.solver.look_ahead', 'quantile_nodes'),
    ('expected_costs (probe and batch)', 'ground_height_corrector.model.state_aware',
     'StatePredictor.expected_costs'),
    ('  plan_batch', 'ground_height_corrector.model.state_aware', 'StatePredictor.plan_batch'),
    ('  the pairs\' lanes', 'ground_height_corrector.model.state_aware',
     'StatePredictor._plan_lanes'),
    ('    lane pool: kernel + hand-off', 'ground_height_corrector.model.lanes',
     'LanePool.run_kernel'),
    ('    raw_indicators', 'ground_height_corrector.model.state_aware', 'ind.raw_indicators'),
    ('  cost_and_falls', 'ground_height_corrector.model.state_aware', 'ind.cost_and_falls'),
    ('periodic swing choice', 'ground_height_corrector.solver.look_ahead',
     'LookAhead._periodic_swing_at'),
)


def _resolve(module_name: str, path: str):
    import importlib
    owner = importlib.import_module(module_name)
    *parents, name = path.split('.')
    for part in parents:
        owner = getattr(owner, part, None)
        if owner is None:
            return None, None
    return (owner, name) if hasattr(owner, name) else (None, None)


def install_timers(totals: dict, counts: dict) -> list:
    """Wrap every stage present; return the (owner, name, original) to undo it."""
    undo = []
    for label, module_name, path in STAGES:
        owner, name = _resolve(module_name, path)
        if owner is None:
            continue
        original = getattr(owner, name)

        def wrapped(*args, _original=original, _label=label, **kwargs):
            start = time.perf_counter()
            try:
                return _original(*args, **kwargs)
            finally:
                totals[_label] += time.perf_counter() - start
                counts[_label] += 1
        setattr(owner, name, wrapped)
        undo.append((owner, name, original))
    return undo


def main(argv=None) -> int:
    """Time the stages, then cProfile; print both."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=200)
    parser.add_argument('--sigma', type=float, default=0.02)
    parser.add_argument('--top', type=int, default=18)
    args = parser.parse_args(argv)
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config()
    solver = Solver(config.replace(solver={'swing_heights': list(HEIGHTS)}), num_threads=2)
    solver.warm_up()
    base = dataclasses.replace(solver.state_predictor().orbit_state(0.0), stance_plan=0.0,
                               other_plan=0.0)
    rng = np.random.default_rng(0)
    states = [dataclasses.replace(base, phi=base.phi + rng.normal(0, 0.03),
                                  phi_rate=base.phi_rate + rng.normal(0, 0.2))
              for _ in range(args.repeat)]
    for state in states[:5]:                      # compile, fill the periodic caches
        solver.solve_from_state_plan(0.1, args.sigma, state=state)
    calm_before = solver.plan_calm
    totals, counts = collections.defaultdict(float), collections.defaultdict(int)
    undo = install_timers(totals, counts)
    wall, cpu, lanes = [], [], []
    for state in states:
        w, c = time.perf_counter(), time.process_time()
        answer = solver.solve_from_state_plan(0.1, args.sigma, state=state)
        wall.append(1e3 * (time.perf_counter() - w))
        cpu.append(1e3 * (time.process_time() - c))
        lanes.append(answer.simulated)
    for owner, name, original in undo:
        setattr(owner, name, original)
    n = len(states)
    print(f'{n} look-aheads with swing heights {HEIGHTS}, σ = {args.sigma} m, 2 threads; '
          f'{solver.plan_calm - calm_before} calm (gated); lanes per answer '
          f'{int(np.median(lanes))}')
    print(f'answer wall p50 {np.median(wall):.2f} ms, p99 {np.percentile(wall, 99):.2f} ms, '
          f'process CPU p50 {np.median(cpu):.2f} ms')
    print(f'{"stage (mean per answer; nested stages are indented)":52} {"ms":>7} {"calls":>6}')
    for label, _module, _path in STAGES:
        if counts.get(label):
            print(f'{label:52} {1e3 * totals[label] / n:7.3f} {counts[label] / n:6.1f}')
    profile = cProfile.Profile()
    profile.enable()
    for state in states:
        solver.solve_from_state_plan(0.1, args.sigma, state=state)
    profile.disable()
    stream = io.StringIO()
    pstats.Stats(profile, stream=stream).sort_stats('tottime').print_stats(args.top)
    print('\ncProfile, by own time (totals over the answers; slower under the profiler):')
    print('\n'.join(line for line in stream.getvalue().splitlines()
                    if line.strip() and not line.startswith(('   Ordered', '   List'))))
    return 0


if __name__ == '__main__':
    sys.exit(main())
