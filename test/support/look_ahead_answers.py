"""The look-ahead's answers on a spread of robot states, stored bit for bit.

``test/data/look_ahead_answers.json`` holds what the look-ahead answered before its
batch was restructured for speed (made with the command below, on that code); the
test ``test_look_ahead_answers.py`` asks the current code the same questions and
requires every number to be the same float (stored as ``float.hex``).

    cd test && python -m support.look_ahead_answers data/look_ahead_answers.json

The spread: phases before touchdown and in double support, calm and tilted states,
level and non-level plans, contact heights off the plan, σ from 5 to 30 mm, μ from
−2 to +5 cm; with the configured risk gate, and with the swing heights
0.03, 0.04, 0.05, 0.06 m on and off.
"""

from __future__ import annotations

import dataclasses
import json
import sys

import numpy as np

HEIGHTS = (0.03, 0.04, 0.05, 0.06)
FIELDS = ('z_exp', 'offset', 'swing_height', 'expected_cost', 'fall_probability',
          'expected_cost_at_mu', 'fall_probability_at_mu', 'simulated')


def cases(count: int = 24, seed: int = 5) -> list[dict]:
    """Return the states asked (RobotState fields relative to the orbit's) and estimates."""
    rng = np.random.default_rng(seed)
    phases = (0.0, 0.12, 0.3, 0.45, 0.62, 0.7, 0.78)
    out = []
    for i in range(count):
        tilted = i % 3 != 0
        out.append({
            'phase': float(phases[i % len(phases)]),
            'd_phi': float(rng.normal(0.0, 0.04)) if tilted else 0.0,
            'd_phi_rate': float(rng.normal(0.0, 0.25)) if tilted else 0.0,
            'stance_plan': float(rng.choice([0.0, 0.0, 0.02, -0.01])),
            'other_plan': float(rng.choice([0.0, 0.0, 0.015, -0.02])),
            'stance_height': float(rng.choice([0.0, 0.0, 0.004, -0.003])),
            'other_height': float(rng.choice([0.0, 0.0, -0.005, 0.003])),
            'mu': float(rng.choice([-0.02, 0.0, 0.03, 0.05])),
            'sigma': float(rng.choice([0.005, 0.01, 0.02, 0.03])),
        })
    return out


def solvers(config=None):
    """(name, Solver) of the answers stored: swing heights off and on, 2 threads."""
    from ground_height_corrector.model.params import load_config
    from ground_height_corrector.solver import Solver
    config = load_config() if config is None else config
    return [('plain', Solver(config, num_threads=2)),
            ('swing', Solver(config.replace(solver={'swing_heights': list(HEIGHTS)}),
                             num_threads=2))]


def state_of(solver, case: dict):
    """Return the RobotState of ``case``: the orbit's at its phase, moved as it says."""
    orbit = solver.state_predictor().orbit_state(case['phase'])
    return dataclasses.replace(
        orbit, phi=orbit.phi + case['d_phi'], phi_rate=orbit.phi_rate + case['d_phi_rate'],
        stance_plan=case['stance_plan'], other_plan=case['other_plan'],
        stance_height=case['stance_height'], other_height=case['other_height'])


def answer(solver, case: dict) -> dict:
    """Return the look-ahead's answer to ``case``: source and FIELDS (floats as hex)."""
    solution = solver.solve_from_state_plan(case['mu'], case['sigma'],
                                            state=state_of(solver, case))
    out = {'source': solution.source}
    for name in FIELDS:
        value = getattr(solution, name)
        out[name] = value if isinstance(value, int) else float(value).hex()
    return out


def make() -> dict:
    """Every case's answer of every solver."""
    table = cases()
    answers = {}
    for name, solver in solvers():
        solver.warm_up()
        answers[name] = [answer(solver, case) for case in table]
    return {'heights': list(HEIGHTS), 'cases': table, 'answers': answers}


def main(argv=None) -> int:
    """Write the answers to the file named on the command line."""
    argv = sys.argv[1:] if argv is None else argv
    with open(argv[0], 'w', encoding='utf-8') as stream:
        json.dump(make(), stream, indent=1)
        stream.write('\n')
    return 0


if __name__ == '__main__':
    sys.exit(main())
