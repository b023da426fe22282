"""The closed-loop demo: perception -> corrector -> walking robot, over real ROS topics.

Perception, the corrector and the robot are ROS nodes in one process and one
multi-threaded executor, talking only over topics. The same terrain and sensor noise
are walked once per run kind (``RUNS``): ``baseline`` plans every foothold at the
perceived μ; ``periodic`` at the answer of a corrector fed neither a robot state nor
touchdowns (what a controller that publishes only estimates and walking parameters
gets); ``corrected`` at the answer of the corrector in its default configuration with
the robot publishing its state (``robot_state``) and every touchdown, as a controller
that follows the README does; with ``--swing-heights``, ``corrected_swing`` is the same
with the corrector choosing the swing apex too and the robot walking it. Each kind has
a corrector of its own (a fresh node), so no run's answers depend on another kind's;
the sensor model is reset before each run. The robot (plant) differs from the
corrector's internal model by ``--mismatch``.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time

import numpy as np

from ground_height_corrector.analysis import Progress
from ground_height_corrector.model.params import ConfigError, load_config, PREDICTIONS
from ground_height_corrector.sim import stats
from ground_height_corrector.sim.evaluate import add_setting_arguments, command_line, \
    make_plant, parse_seeds, plant_config, seed_world, settings_from_args, write_json

DEFAULT_SEEDS = '1,2,3'


@dataclasses.dataclass(frozen=True)
class RunKind:
    """What the robot of one run kind does: which height it walks, what it publishes."""

    name: str
    follows_corrector: bool     # plans at corrected_surface (else at the perceived μ)
    publishes_state: bool       # robot_state before every footstep request
    touchdowns: bool            # every touchdown, for the corrector's sensor model
    swing: bool = False         # the corrector chooses the swing apex; the robot walks it
    # The corrector builds the state from the robot's odometry and IMU (its step timer from
    # the touchdowns: the robot waits the double support out after each one).
    bridge: bool = False


RUNS = (RunKind('baseline', False, False, False), RunKind('periodic', True, False, False),
        RunKind('corrected', True, True, True), RunKind('corrected_swing', True, True, True,
                                                        swing=True),
        RunKind('corrected_bridge', True, True, True, bridge=True))


def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector demo`` (the setting options are evaluate's)."""
    add_setting_arguments(parser, DEFAULT_SEEDS)
    parser.add_argument('--out', default='out/demo', help='output directory for the PNG')
    parser.add_argument('--record', default=None, metavar='FILE.mcap',
                        help='record every topic of the demo into this bag (rosbag2 MCAP '
                             'layout); replay it with ground-height-corrector replay')
    parser.add_argument('--no-plot', action='store_true')
    parser.add_argument('--swing-heights', default=None, metavar='H1,H2,...',
                        help='add a corrected_swing run: the corrector chooses the swing apex '
                             'among these [m] (solver.swing_heights, recommended '
                             '0.03,0.04,0.05,0.06; footstep_risk) and the robot walks it')
    parser.add_argument('--no-feedback', action='store_true',
                        help='the robot of the corrected runs reports no touchdowns')
    parser.add_argument('--bridge', action='store_true',
                        help='add a corrected_bridge run: the corrector builds the robot state '
                             'from the robot\'s odometry and IMU (node.robot_state_source '
                             'odometry_imu); the robot waits each double support out in real '
                             'time')
    parser.add_argument('--prediction', default=None, choices=PREDICTIONS,
                        help="the corrector's node.prediction (default: the configuration's)")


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
    from visualization_msgs.msg import MarkerArray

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
    ) + ((RecordedTopic(markers_topic(), MarkerArray),) if node.markers else ()) + (
        (RecordedTopic(node.risk_topic, JointState),) if config.solver.swing_heights else ())


def markers_topic(namespace: str = '/') -> str:
    """Return the corrector's ``~/markers`` as an absolute name (for the recorder)."""
    from ground_height_corrector.model.params import NODE_NAME
    from ground_height_corrector.ros.marker_output import TOPIC
    return namespace.rstrip('/') + '/' + NODE_NAME + TOPIC[1:]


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

    def __init__(self, config, record=None, executor_threads=4):
        import threading

        import rclpy
        from rclpy.executors import MultiThreadedExecutor

        from ground_height_corrector.node import GroundHeightCorrector
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.corrector = GroundHeightCorrector(context=self.context,
                                               parameter_overrides=_overrides(config))
        self.executor = MultiThreadedExecutor(num_threads=executor_threads, context=self.context)
        self.executor.add_node(self.corrector)
        self._control = rclpy.create_node('demo_control', context=self.context)
        self.executor.add_node(self._control)
        self.recorder = None
        if record:
            from ground_height_corrector.bags.recorder import (
                BagRecorder, PARAMETERS_METADATA, parameters_metadata)
            os.makedirs(os.path.dirname(os.path.abspath(record)), exist_ok=True)
            # The corrector's parameters go into the bag: a replay starts from the same
            # model, grid and warm-up curve.
            self.recorder = BagRecorder(
                record, recorded_topics(config), context=self.context,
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

    def walk(self, kind: RunKind, plant, mu, sigma, steps, seed, progress, timeout,
             feedback=True):
        """Walk ``steps`` footsteps as run ``kind``; returns a RunSummary.

        The corrector's sensor model is reset first; ``feedback`` False: no touchdowns.
        """
        from ground_height_corrector.sim.nodes import TerrainPerceptionSim, WalkingRobotSim
        self.reset_sensor_model()
        touchdowns = kind.touchdowns and feedback
        perception = TerrainPerceptionSim(mu, sigma, plant.gait.step_length,
                                          context=self.context)
        mode = kind.name
        robot = WalkingRobotSim(plant, steps, 'corrected' if kind.follows_corrector
                                else 'baseline', context=self.context, swing=kind.swing,
                                on_step=lambda r: progress.advance(1, f'seed {seed} {mode}'),
                                touchdown_rng=np.random.default_rng([seed, 2]) if touchdowns
                                else None, publish_state=kind.publishes_state,
                                double_support=plant.gait.t_ds if kind.bridge else 0.0)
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
        if touchdowns:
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


def run_seed(graph, kind: RunKind, setting, plant_cfg, seed, steps, progress, feedback=True):
    """One run of ``kind`` on one seed's terrain; returns (summary, mu, terrain)."""
    terrain, mu, sigma = seed_world(setting, seed, steps)
    plant = make_plant(setting.plant, plant_cfg, terrain.heights)
    run = graph.walk(kind, plant, mu, sigma, steps, seed, progress,
                     timeout=60.0 + (2.0 if setting.plant == 'mujoco' else 0.5) * steps,
                     feedback=feedback)
    return run, mu, terrain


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
    bridge = ''
    if values.get('state_bridge.odometry_messages'):     # node.robot_state_source odometry_imu
        refused = ', '.join(f'{k.rsplit(".", 1)[1]} {v}' for k, v in sorted(values.items())
                            if k.startswith(('rejected.state_bridge.', 'state_bridge.waiting.'))
                            and v)
        bridge = (f'; states from odometry and IMU {values["state_bridge.states"]} '
                  f'(refused: {refused or "none"})')
    return (f'answers {answers or "none"}; robot states received {values["robot_states"]}, '
            f'periodic instead of the look-ahead: {fallbacks or "none"}{bridge}')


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


def demo_config(args):
    """Return the corrector's configuration: the packaged one (or --config), --prediction."""
    config = load_config(getattr(args, 'config', None))
    if args.step_length is not None:
        config = config.replace(walking={'step_length': args.step_length})
    if args.prediction is not None:
        config = config.replace(node={'prediction': args.prediction})
    return config


def kinds_to_run(args, config):
    """Return the run kinds of this demo, each with its corrector's configuration."""
    kinds = [(k, config) for k in RUNS if not k.swing and not k.bridge]
    if getattr(args, 'swing_heights', None):
        from ground_height_corrector.sim.evaluate import parse_swing_heights
        swing = config.replace(solver={'swing_heights': parse_swing_heights(args.swing_heights)})
        kinds.append((RUNS[3], swing))
    if getattr(args, 'bridge', False):
        from ground_height_corrector.sim.policies import BRIDGE_ROBOT
        kinds.append((RUNS[4], config.replace(node=BRIDGE_ROBOT)))
    return kinds


def main(args) -> int:
    """Run the demo for every setting and seed; print the tables; write the PNG and JSON."""
    _loopback_environment()
    config = demo_config(args)
    if args.steps < 5:
        raise ConfigError('--steps must be at least 5')
    seeds = parse_seeds(args.seed)
    settings = settings_from_args(args)
    kinds = kinds_to_run(args, config)
    print(f'ground_height_corrector demo: {len(settings)} setting(s) × {len(seeds)} seed(s) × '
          f'{args.steps} footsteps, runs {", ".join(k.name for k, _ in kinds)} '
          f'(node.prediction {config.node.prediction}'
          f'{", no touchdowns" if args.no_feedback else ""}), s = {config.walking.step_length} '
          f'm; ROS discovery: {os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE")}, domain '
          f'{os.environ.get("ROS_DOMAIN_ID", "0")}', flush=True)
    progress = Progress(len(kinds) * args.steps * len(seeds) * len(settings), 'walking')
    start = time.perf_counter()
    runs = {}           # (setting, seed, kind) -> (RunSummary, mu, terrain)
    # The baseline and periodic runs share a corrector (the baseline never asks it) and
    # the recording: the answers a replay of the bag reproduces. Every other kind gets a
    # corrector of its own.
    groups = [[kinds[0], kinds[1]]] + [[k] for k in kinds[2:]]
    for index, group in enumerate(groups):
        graph = DemoGraph(group[-1][1], record=args.record if index == 0 else None)
        try:
            for setting in settings:
                plant_cfg = plant_config(setting, config)
                for kind, _ in group:
                    for seed in seeds:
                        runs[setting.name, seed, kind.name] = run_seed(
                            graph, kind, setting, plant_cfg, seed, args.steps, progress,
                            feedback=not args.no_feedback)
            print(f'corrector of the {" and ".join(k.name for k, _ in group)} runs: '
                  + prediction_line(graph.corrector.diagnostic_values()), flush=True)
        finally:
            recorded = graph.close()     # also on Ctrl-C: the bag is finished and readable
            if graph.recorder is not None:
                print(f'recorded {sum(recorded.values())} messages into {args.record}: '
                      + ', '.join(f'{t} {n}' for t, n in sorted(recorded.items())), flush=True)
    summaries = []
    for setting in settings:
        rows, results = [], []
        for seed in seeds:
            for kind, _ in kinds:
                run, mu, _ = runs[setting.name, seed, kind.name]
                results.append(run.result(setting.name, mu))
                rows.append({**stats.run_summary(results[-1]), 'retries': run.retries})
        summary = stats.summarize_setting(setting.name, results, 'baseline',
                                          setting.describe(), setting.parameters())
        summaries.append(summary)
        print(format_table(rows))
        for seed in seeds:
            for kind, _ in kinds:
                run = runs[setting.name, seed, kind.name][0]
                if run.learned and run.learned.get('sensor_model_samples'):
                    print(learned_line(run))
        print(stats.format_setting(summary), flush=True)
    print(f'{time.perf_counter() - start:.1f} s')
    if not args.no_plot:
        os.makedirs(args.out, exist_ok=True)
        setting, seed = settings[0], seeds[0]
        base, mu, terrain = runs[setting.name, seed, 'baseline']
        corrected = runs[setting.name, seed, 'corrected'][0]
        path = os.path.join(args.out, 'demo.png')
        plot(path, (base, corrected), mu, terrain, f'seed {seed}, setting {setting.name}: '
                                                   f'{setting.describe()}')
        print(f'figure: {path}')
    if args.json:
        write_json(args.json, stats.summary_document(summaries, command_line()))
        print(f'summary: {args.json}')
    sys.stdout.flush()
    return 0
