"""Side-by-side timing of one answer: periodic full solve vs the state-aware answers.

Variants interleaved in one process so ratios hold on a busy machine. Reports the
median and p99 wall time and the median CPU time of the calling thread and of the
process (the process time includes the lane pool's helper) per estimate.

    python doc/state_aware/speed.py --repeat 200 --threads 2
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np


def main(argv=None):
    """Time the variants; print one row each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeat', type=int, default=200)
    parser.add_argument('--threads', type=int, default=2)
    parser.add_argument('--sigma', type=float, default=0.01)
    args = parser.parse_args(argv)
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config().replace(indicator={'fall_penalty': 1000.0})
    # The look-ahead rows without the risk gate (its own rows below): the full batch.
    config = config.replace(solver={'plan_min_risk': 0.0})
    solver = Solver(config, num_threads=args.threads)
    plain_gated = Solver(config.replace(solver={'plan_min_sigma': 0.0, 'plan_min_risk': 0.1}),
                         num_threads=args.threads)
    solver.warm_up()
    # The look-ahead's horizon: the configured one (solver.plan_further_steps) and two steps.
    two_steps = Solver(config.replace(solver={'plan_further_steps': 2}), num_threads=args.threads)
    # The look-ahead over (offset, swing height) pairs (plan_swing both): 11 offsets x 4 apexes.
    pairs = Solver(config.replace(solver={'swing_heights': [0.03, 0.04, 0.05, 0.06],
                                          'plan_swing': 'both'}), num_threads=args.threads)
    # The same, answering periodically where no error node falls at μ (solver.plan_min_risk).
    gated = Solver(config.replace(solver={'swing_heights': [0.03, 0.04, 0.05, 0.06],
                                          'plan_swing': 'both', 'plan_min_sigma': 0.0,
                                          'plan_min_risk': 0.1}), num_threads=args.threads)
    predictor = solver.state_predictor()
    rng = np.random.default_rng(0)

    def state():
        base = predictor.orbit_state(0.0)
        return dataclasses.replace(base, phi=base.phi + rng.normal(0, 0.03),
                                   phi_rate=base.phi_rate + rng.normal(0, 0.2))

    variants = {
        'periodic full solve (new walking)': lambda s: solver.solve(0.1, args.sigma,
                                                                    use_cache=False),
        'state-aware, 161 points': lambda s: solver.solve_from_state(0.1, args.sigma, state=s),
        'state plan, candidates x nodes': lambda s: solver.solve_from_state_plan(
            0.1, args.sigma, state=dataclasses.replace(s, stance_plan=0.0, other_plan=0.0)),
        'state plan, gated by the risk at μ': lambda s: plain_gated.solve_from_state_plan(
            0.1, args.sigma, state=dataclasses.replace(s, stance_plan=0.0, other_plan=0.0)),
        'state plan, 2 steps after touchdown': lambda s: two_steps.solve_from_state_plan(
            0.1, args.sigma, state=dataclasses.replace(s, stance_plan=0.0, other_plan=0.0)),
        'state plan, offsets x 4 swing heights (both)': lambda s: pairs.solve_from_state_plan(
            0.1, args.sigma, state=dataclasses.replace(s, stance_plan=0.0, other_plan=0.0)),
        'the same, gated by the risk at μ': lambda s: gated.solve_from_state_plan(
            0.1, args.sigma, state=dataclasses.replace(s, stance_plan=0.0, other_plan=0.0)),
    }
    for fn in variants.values():        # compile / fill caches
        fn(state())
    wall = {k: [] for k in variants}
    thread_cpu = {k: [] for k in variants}
    proc_cpu = {k: [] for k in variants}
    for _ in range(args.repeat):
        s = state()
        for name, fn in variants.items():
            w, t, p = time.perf_counter(), time.thread_time(), time.process_time()
            fn(s)
            wall[name].append(1e3 * (time.perf_counter() - w))
            thread_cpu[name].append(1e3 * (time.thread_time() - t))
            proc_cpu[name].append(1e3 * (time.process_time() - p))
    ref = np.median(wall['periodic full solve (new walking)'])
    print(f'{args.threads} threads, σ = {args.sigma} m, {args.repeat} estimates per variant')
    print(f'{"variant":44} {"p50 ms":>7} {"p99 ms":>7} {"ratio":>6} {"thread CPU":>10} '
          f'{"process CPU":>11}')
    for name in variants:
        print(f'{name:44} {np.median(wall[name]):7.2f} {np.percentile(wall[name], 99):7.2f} '
              f'{np.median(wall[name]) / ref:6.2f} {np.median(thread_cpu[name]):10.2f} '
              f'{np.median(proc_cpu[name]):11.2f}')
    print(f'calm states (answered periodically) of {args.repeat + 1}: '
          f'{plain_gated.plan_calm} without swing heights, {gated.plan_calm} with')
    return 0


if __name__ == '__main__':
    sys.exit(main())
