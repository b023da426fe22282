"""The closed-loop demo: perception -> corrector -> walking robot, over real ROS topics.

Three nodes in one process and one multi-threaded executor, talking only over
topics. The same terrain and sensor noise are walked twice: ``baseline`` plans
every foothold at the perceived μ, ``corrected`` at the corrector's z_exp,opt.
The robot (plant) differs from the corrector's internal model by ``--mismatch``.
In the corrected run the robot reports every touchdown (``touchdown`` topic), so the
corrector learns the sensor's real error as it walks (``--no-feedback``: it does not);
the sensor model is reset before each corrected run, so that runs stay independent.
``--prediction`` sets the corrector's ``node.prediction``; with ``state`` or
``state_plan`` the robot publishes its state (``robot_state`` topic) before every
footstep request.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import numpy as np

from ground_height_corrector.analysis import Progress
from ground_height_corrector.model.params import (ConfigError, load_config, PREDICTIONS,
                                                  STATE_PREDICTIONS)
from ground_height_corrector.sim import stats
from ground_height_corrector.sim.evaluate import add_setting_arguments, command_line, \
    make_plant, parse_seeds, plant_config, seed_world, settings_from_args, write_json

DEFAULT_SEEDS = '1,2,3'


def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector demo`` (the setting options are evaluate's)."""
    add_setting_arguments(parser, DEFAULT_SEEDS)
    parser.add_argument('--out', default='out/demo', help='output directory for the PNG')
    parser.add_argument('--record', default=None, metavar='FILE.mcap',
                        help='record every topic of the demo into this bag (rosbag2 MCAP '
                             'layout); replay it with ground-height-corrector replay')
    parser.add_argument('--no-plot', action='store_true')
    parser.add_argument('--swing-heights', default=None, metavar='H1,H2,...',
                        help='candidate swing heights [m] (solver.swing_heights): the corrector '
                             'also recommends the swing height (footstep_risk) and the robot '
                             'of the corrected run walks it')
    parser.add_argument('--no-feedback', action='store_true',
                        help='the robot reports no touchdowns: the corrector plans with the '
                             'claimed (μ, σ)')
    parser.add_argument('--prediction', default=None,
                        choices=PREDICTIONS,
                        help="the corrector's K curves (node.prediction; default: the "
                             "configuration's): periodic, state (the robot publishes its "
                             'state on robot_state), state_plan (the same state, the '
                             'look-ahead on its plan), ensemble, or walked (the walked '
                             'offsets: solver.walked_file, else the packaged ones)')


@dataclasses.dataclass
class RunSummary:
    """One walk over one terrain."""

    mode: str
    seed: int
    records: list
    heights: dict           # foothold -> planned height
    retries: int
    seconds: float
    learned: dict | None = None     # the corrector's sensor model after the run

    @property
    def abs_phi(self) -> np.ndarray:
        """max|φ| per step [rad]."""
        return np.array([r.abs_phi_max for r in self.records])

    def result(self, setting: str, mu) -> stats.RunResult:
        """Return the run for the shared statistics."""
        return stats.RunResult.from_records(setting, self.mode, self.seed, self.records, mu,
                                            seconds=self.seconds)


def recorded_topics(config):
    """Every topic of the demo, as ``demo --record`` records it (one line per topic)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseWithCovarianceStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ground_height_corrector.bags.recorder import RecordedTopic
    node = config.node
    return (
        RecordedTopic(node.surface_topic, PoseWithCovarianceStamped),
        RecordedTopic(node.walking_topic, Float64MultiArray),
        RecordedTopic(node.output_topic, PoseWithCovarianceStamped),
        RecordedTopic('footstep_request', PointStamped),
        RecordedTopic(node.touchdown_topic, PointStamped),
        RecordedTopic('/diagnostics', DiagnosticArray),
        RecordedTopic(events_topic(), DiagnosticArray),
    ) + ((RecordedTopic(node.risk_topic, JointState),) if config.solver.swing_heights else ())


def events_topic(namespace: str = '/') -> str:
    """Return the corrector's ``~/solver_events`` as an absolute name (for the recorder)."""
    from ground_height_corrector.model.params import NODE_NAME
    from ground_height_corrector.ros.outputs import EVENTS_TOPIC
    return namespace.rstrip('/') + '/' + NODE_NAME + EVENTS_TOPIC[1:]


def _loopback_environment() -> None:
    # The demo is self-contained: keep DDS discovery on this machine unless the user
    # decided otherwise. Must happen before rclpy is imported.
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


class DemoGraph:
    """One ROS context, one multi-threaded executor and the corrector for the whole demo.

    Each run adds a fresh perception node and robot node (the plant) and removes
    them afterwards; the corrector keeps running like it would on a robot.
    """

    def __init__(self, config, args, executor_threads=4):
        import threading

        import rclpy
        from rclpy.executors import MultiThreadedExecutor

        from ground_height_corrector.node import GroundHeightCorrector
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        overrides = (_overrides(config) if getattr(args, 'config', None)
                     or config.solver.swing_heights else [])
        if getattr(args, 'prediction', None):
            from rclpy.parameter import Parameter
            names = ('node.prediction', 'solver.walked_file')
            overrides = [p for p in overrides if p.name not in names] + [
                Parameter('node.prediction', value=args.prediction),
                Parameter('solver.walked_file', value=config.solver.walked_file)]
        self.corrector = GroundHeightCorrector(context=self.context,
                                               parameter_overrides=overrides)
        self.executor = MultiThreadedExecutor(num_threads=executor_threads, context=self.context)
        self.executor.add_node(self.corrector)
        self._control = rclpy.create_node('demo_control', context=self.context)
        self.executor.add_node(self._control)
        self.recorder = None
        if getattr(args, 'record', None):
            from ground_height_corrector.bags.recorder import (
                BagRecorder, PARAMETERS_METADATA, parameters_metadata)
            os.makedirs(os.path.dirname(os.path.abspath(args.record)), exist_ok=True)
            # The corrector's parameters go into the bag: a replay starts from the same
            # model, grid and warm-up curve.
            self.recorder = BagRecorder(
                args.record, recorded_topics(config), context=self.context,
                metadata={PARAMETERS_METADATA: parameters_metadata(self.corrector)})
            self.executor.add_node(self.recorder)
        self._spinner = threading.Thread(target=self._spin, name='demo-executor', daemon=True)
        self._spinner.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass

    def reset_sensor_model(self, timeout=5.0):
        """Call the corrector's ~/reset_sensor_model service (a fresh model per run)."""
        from std_srvs.srv import Trigger
        client = self._control.create_client(
            Trigger, self.corrector.get_fully_qualified_name() + '/reset_sensor_model')
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise RuntimeError('the corrector offers no reset_sensor_model service')
            future = client.call_async(Trigger.Request())
            end = time.monotonic() + timeout
            while not future.done() and time.monotonic() < end:
                time.sleep(0.01)
            if not (future.done() and future.result().success):
                raise RuntimeError('reset_sensor_model did not succeed')
        finally:
            self._control.destroy_client(client)

    def walk(self, mode, plant, mu, sigma, steps, seed, progress, timeout, feedback=False):
        """Walk ``steps`` footsteps in ``mode``; returns a RunSummary.

        ``feedback``: the robot reports its touchdowns (noise drawn from the seed), after
        a reset of the corrector's sensor model.
        """
        from ground_height_corrector.sim.nodes import TerrainPerceptionSim, WalkingRobotSim
        if feedback:
            self.reset_sensor_model()
        perception = TerrainPerceptionSim(mu, sigma, plant.gait.step_length,
                                          context=self.context)
        publish_state = (mode == 'corrected' and self.corrector.config.node.prediction
                         in STATE_PREDICTIONS)
        robot = WalkingRobotSim(plant, steps, mode, context=self.context,
                                swing=bool(self.corrector.config.solver.swing_heights),
                                on_step=lambda r: progress.advance(1, f'seed {seed} {mode}'),
                                touchdown_rng=np.random.default_rng([seed, 2]) if feedback
                                else None, publish_state=publish_state)
        start = time.perf_counter()
        self.executor.add_node(perception)
        self.executor.add_node(robot)
        try:
            if not robot.done.wait(timeout):
                raise RuntimeError(f'{mode} run of seed {seed} stalled at step {plant.step}')
        finally:
            self.executor.remove_node(robot)
            self.executor.remove_node(perception)
            time.sleep(0.2)                 # let callbacks already dispatched finish
            robot.destroy_node()
            perception.destroy_node()
        learned = None
        if feedback:
            time.sleep(0.1)                 # the last touchdown reaches the corrector
            learned = self.corrector.feedback.values()
        return RunSummary(mode, seed, plant.records, dict(robot.heights), robot.retries,
                          time.perf_counter() - start, learned)

    def close(self):
        """Stop the executor, finish the recording, stop the corrector and the context.

        Returns the messages recorded per topic (empty without a recording).
        """
        import rclpy
        self.executor.shutdown(timeout_sec=2.0)
        counts = {}
        if self.recorder is not None:
            counts = self.recorder.close()
            self.recorder.destroy_node()
        self._control.destroy_node()
        self.corrector.destroy_node()
        rclpy.shutdown(context=self.context)
        self._spinner.join(timeout=2.0)
        return counts


def run_pair(graph, setting, plant_cfg, seed, steps, progress, feedback=True):
    """Baseline and corrected walks of one seed; returns (summaries, mu, sigma, terrain)."""
    terrain, mu, sigma = seed_world(setting, seed, steps)
    summaries = []
    for mode in ('baseline', 'corrected'):
        plant = make_plant(setting.plant, plant_cfg, terrain.heights)
        summaries.append(graph.walk(mode, plant, mu, sigma, steps, seed, progress,
                                    timeout=60.0 + (2.0 if setting.plant == 'mujoco' else 0.5)
                                    * steps, feedback=feedback and mode == 'corrected'))
    return summaries, mu, sigma, terrain


def learned_line(run) -> str:
    """Describe what the corrector's sensor model learned in a run (b, c with their sd)."""
    v = run.learned

    def number(key, scale, digits):
        value = v[key]
        return 'none' if value is None else f'{scale * value:+.{digits}f}'
    return (f'seed {run.seed} {run.mode}: sensor model {v["sensor_model_in_use"]}, '
            f'{v["sensor_model_samples"]} touchdowns, b = {number("sensor_model_bias_m", 1e3, 2)}'
            f' ± {number("sensor_model_bias_sd_m", 1e3, 2).lstrip("+")} mm, c = '
            f'{number("sensor_model_scale", 1, 3).lstrip("+")} ± '
            f'{number("sensor_model_scale_sd", 1, 3).lstrip("+")}')


def prediction_line(values) -> str:
    """Describe where the corrector's answers came from (its diagnostics' counters)."""
    answers = ', '.join(f'{k.split(".", 1)[1]} {v}' for k, v in sorted(values.items())
                        if k.startswith('answers.') and v)
    fallbacks = ', '.join(f'{k.split(".", 1)[1]} {v}' for k, v in sorted(values.items())
                          if k.startswith('state_fallback.') and v)
    return (f'corrector ({values["prediction"]} prediction; it answers the baseline runs\' '
            f'estimates too): answers {answers or "none"}; '
            f'robot states received {values["robot_states"]}, periodic instead of state: '
            f'{fallbacks or "none"}')


def _overrides(config):
    from rclpy.parameter import Parameter
    return [Parameter(name, value=list(v) if isinstance(v, tuple) else v)
            for name, v in config.flat_items().items()]


def format_table(rows) -> str:
    """Fixed-width table of run rows (``stats.run_summary`` plus ``retries``)."""
    head = (f'{"seed":>4} {"run":9} {"steps":>5} {"falls":>5} {"mean max|φ|":>12} '
            f'{"p95 max|φ|":>11} {"t_sat [s]":>9} {"offset [mm]":>11}  fall reasons')
    lines = [head, '-' * len(head)]
    for r in rows:
        reasons = ', '.join(f'{k} {v}' for k, v in r['falls_by_reason'].items() if v)
        lines.append(f'{r["seed"]:>4} {r["mode"]:9} {r["steps"]:>5} {r["falls"]:>5} '
                     f'{r["mean_abs_phi"]:>12.4f} {r["p95_abs_phi"]:>11.4f} '
                     f'{r["mean_t_sat_s"] * r["steps"]:>9.2f} {r["mean_offset_m"] * 1e3:>+11.2f}'
                     f'  {reasons} (retries {r["retries"]}, {r["seconds"]:.1f} s)'.rstrip())
    return '\n'.join(lines)


def plot(path, pair, mu, terrain, title):
    """Terrain, μ and corrected heights; max|φ| per step (falls marked); the difference."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    base, corr = pair
    n = len(base.records)
    footholds = np.arange(1, n + 1)
    fig, (ax0, ax1, ax2) = plt.subplots(3, 1, figsize=(11, 9), sharex=True,
                                        height_ratios=[1.2, 1.2, 0.8])
    ax0.step(footholds, 1000 * terrain.heights[footholds + 1], where='mid', color='k',
             label='terrain (real)')
    ax0.plot(footholds, 1000 * mu[footholds + 1], '.', color='tab:blue', ms=3,
             label='perceived μ (baseline plan)')
    zc = np.array([corr.heights.get(j, np.nan) for j in footholds])
    ax0.plot(footholds, 1000 * zc, 'x', color='tab:orange', ms=3, label='corrected z_exp')
    ax0.set_ylabel('foothold height [mm]')
    ax0.legend(fontsize=8, ncol=3)
    ax0.set_title(title)
    for summary, color in ((base, 'tab:blue'), (corr, 'tab:orange')):
        ax1.plot(footholds, summary.abs_phi, color=color, lw=0.8,
                 label=f'{summary.mode}: {sum(r.fell for r in summary.records)} falls')
        falls = [r.foothold for r in summary.records if r.fell]
        ax1.plot(falls, [0.2] * len(falls), 'v', color=color, ms=7)
    ax1.set_ylabel('max|φ| in the step [rad]')
    ax1.legend(fontsize=8)
    diff = corr.abs_phi - base.abs_phi
    ax2.bar(footholds, diff, color=np.where(diff < 0, 'tab:green', 'tab:red'), width=1.0)
    ax2.set_ylabel('Δ max|φ| [rad]\n(corrected − baseline)')
    axo = ax2.twinx()
    axo.plot(footholds, 1000 * (zc - mu[footholds + 1]), color='0.3', lw=0.8)
    axo.set_ylabel('z_exp − μ [mm]', color='0.3')
    ax2.set_xlabel('foothold')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args) -> int:
    """Run the demo for every setting and seed; print the tables; write the PNG and JSON."""
    _loopback_environment()
    config = load_config(getattr(args, 'config', None))
    if args.step_length is not None:
        config = config.replace(walking={'step_length': args.step_length})
    if getattr(args, 'swing_heights', None):
        from ground_height_corrector.sim.evaluate import parse_swing_heights
        config = config.replace(solver={'swing_heights': parse_swing_heights(args.swing_heights)})
    if args.steps < 5:
        raise ConfigError('--steps must be at least 5')
    seeds = parse_seeds(args.seed)
    settings = settings_from_args(args)
    if args.prediction is not None:
        walked_file = config.solver.walked_file
        if args.prediction == 'walked':
            from ground_height_corrector.model.walked import file_or_packaged
            walked_file = file_or_packaged(walked_file)
        config = config.replace(node={'prediction': args.prediction},
                                solver={'walked_file': walked_file})
    print(f'ground_height_corrector demo: {len(settings)} setting(s) × {len(seeds)} seed(s) × '
          f'{args.steps} footsteps, baseline (plan at μ) vs corrected (plan at z_exp,opt'
          f'{"" if args.no_feedback else " with touchdown feedback"}, '
          f'{config.node.prediction} prediction), '
          f's = {config.walking.step_length} m; ROS discovery: '
          f'{os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")}, domain '
          f'{os.environ.get("ROS_DOMAIN_ID", "0")}', flush=True)
    progress = Progress(2 * args.steps * len(seeds) * len(settings), 'walking')
    start = time.perf_counter()
    summaries, first = [], None
    graph = DemoGraph(config, args)
    recorded = {}
    try:
        for setting in settings:
            plant_cfg = plant_config(setting, config)
            rows, results, pairs = [], [], []
            for seed in seeds:
                pair, mu, _, terrain = run_pair(graph, setting, plant_cfg, seed, args.steps,
                                                progress, feedback=not args.no_feedback)
                for run in pair:
                    results.append(run.result(setting.name, mu))
                    rows.append({**stats.run_summary(results[-1]), 'retries': run.retries})
                pairs.append(pair)
                if first is None:
                    first = (pair, mu, terrain, seed, setting)
            summary = stats.summarize_setting(setting.name, results, 'baseline',
                                              setting.describe(), setting.parameters())
            summaries.append(summary)
            print(format_table(rows))
            for run in (r for pair_runs in pairs for r in pair_runs if r.learned):
                print(learned_line(run))
            print(stats.format_setting(summary), flush=True)
        print(prediction_line(graph.corrector.diagnostic_values()), flush=True)
    finally:
        recorded = graph.close()     # also on Ctrl-C: the bag is finished and readable
        if graph.recorder is not None:
            print(f'recorded {sum(recorded.values())} messages into {args.record}: '
                  + ', '.join(f'{t} {n}' for t, n in sorted(recorded.items())), flush=True)
    print(f'{time.perf_counter() - start:.1f} s')
    if not args.no_plot:
        os.makedirs(args.out, exist_ok=True)
        pair, mu, terrain, seed, setting = first
        path = os.path.join(args.out, 'demo.png')
        plot(path, pair, mu, terrain, f'seed {seed}, setting {setting.name}: '
                                      f'{setting.describe()}')
        print(f'figure: {path}')
    if args.json:
        write_json(args.json, stats.summary_document(summaries, command_line()))
        print(f'summary: {args.json}')
    sys.stdout.flush()
    return 0
