"""Benchmarks: throughput, solve latency, scaling and start-up, side by side.

    python -m ground_height_corrector.bench [--quick] [--out bench] [--items 1,2,...,9]
        [--only look_ahead] [--json FILE]

(also ``make bench`` and ``ground-height-corrector bench ...``). Everything runs
in one process and one run, and compared variants are interleaved repetition by
repetition, so that their ratios mean something on a noisy machine:

1. one 4.8 s simulation: the numba kernel vs the same model in plain NumPy/Python
   (``ReferenceModel.simulate``, the tests' reference) vs ``scipy.integrate.solve_ivp``
   (RK45, rtol 1e-6) on the continuous-time right-hand side;
2. the full per-footstep solve (``Solver.solve`` with walking parameters not seen
   before: Scenario + K-grid batch from the shared prefix + eq.-5 optimisation) for
   grids of 41/81/161/321 points on 1 and 2 threads, growth with the horizon, the
   cached path, and where the time of a 161-point solve goes;
3. the lane batch written as NumPy arrays with a Python time loop
   (``model/vectorized.py``) against the kernel, with two ablations of the kernel
   (one lane at a time: no cross-lane SIMD; every lane from t = 0: no shared prefix);
4. the ROS node end to end over real topics (loopback, own Context): estimate
   published -> ``corrected_surface`` received, with unchanged walking parameters
   (cache) and with walking parameters changed before every estimate;
5. cold start: import + JIT with an empty numba cache and with a warm one;
6. a new-gait 161-point solve part by part (pattern, periodic-state Newton, shared
   prefix, batch, eq. 5, the rest) with the CPU time per solve and the
   straightforward numba reference (``new_gait``);
7. the robot's common case through the node: walking parameters a small random step
   away from the previous ones before every estimate, inside a K table, the node
   without and with ``solver.table_file`` in alternating blocks (latency p50/p99,
   CPU per estimate);
8. the joint solve over swing heights against the single-height solve, and the node
   with swing heights off and on;
9. ``look_ahead`` (also ``--only look_ahead``): the look-ahead from a robot state, calm and
   risky, without and with swing heights, against its lane floor (its lane-seconds at
   the periodic batch's measured time per lane-second), and through the node with swing
   heights on and a robot state before every estimate (``--json FILE``: the headline).

Every comparison also checks that the variants compute the same thing (to the
tolerance stated next to it), and targets are reported as met or missed. Results
go to ``<out>/results.md`` (with the command that produced them), ``results.json``
and PNG plots.

One module per item (``single_run``, ``solve``, ``batch``, ``node_e2e`` (4 and 7),
``cold_start``, ``new_gait`` (6), ``swing`` (8), ``look_ahead`` (9)), ``common`` for what
they share, ``report`` for results.md and the plots, ``run`` for the command line.
"""

import os

# ROS 2 isolation before anything can import rclpy: discovery on the loopback
# interface only, on this project's domain unless the caller chose one.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', '57')
for _name in ('ROS_STATIC_PEERS', 'ROS_DISCOVERY_SERVER', 'ROS_LOCALHOST_ONLY'):
    os.environ.pop(_name, None)
