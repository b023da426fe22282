"""``ground-height-corrector replay``: its options and the command that writes CSV and plot."""

from __future__ import annotations

import os
import sys

from ground_height_corrector.bags.reader import BagError, BagReader
from ground_height_corrector.replay.bag import EVENTS_TOPIC
from ground_height_corrector.replay.config import choose_config
from ground_height_corrector.replay.output import summary_lines, write_csv
from ground_height_corrector.replay.plotting import plot
from ground_height_corrector.replay.run import replay

EXIT_TRUNCATED = 1          # replayed what could be read of a damaged or unfinished bag


def add_arguments(parser) -> None:
    """Options of ``ground-height-corrector replay``."""
    parser.add_argument('bag', help='MCAP file (rosbag2 MCAP storage, or demo --record)')
    parser.add_argument('--config', dest='replay_config', default=None,
                        help='parameter file of the node that was recorded (default: the '
                             'parameters stored in the bag by demo --record, else the '
                             'packaged defaults)')
    parser.add_argument('--out', default='out/replay', help='output directory (CSV, PNG)')
    parser.add_argument('--estimate-topic', default=None,
                        help='surface estimates (default: the config\'s node.surface_topic)')
    parser.add_argument('--walking-topic', default=None,
                        help='walking parameters (default: node.walking_topic)')
    parser.add_argument('--corrected-topic', default=None,
                        help='the corrector\'s recorded answers (default: node.output_topic)')
    parser.add_argument('--touchdown-topic', default=None,
                        help='measured touchdowns, PointStamped (default: '
                             'node.touchdown_topic)')
    parser.add_argument('--events-topic', default=None,
                        help='the corrector\'s solver events, DiagnosticArray (default: '
                             f'{EVENTS_TOPIC}); without them the order of its solves is '
                             'inferred from the answers')
    parser.add_argument('--ignore-events', action='store_true',
                        help='infer the order of the solves from the answers even if the bag '
                             'has solver events')
    parser.add_argument('--diagnostics-topic', default=None,
                        help='the corrector\'s status, DiagnosticArray (default: /diagnostics)')
    parser.add_argument('--no-plot', action='store_true')


def main(args) -> int:
    """``replay``: 0 done, 1 done on the readable part of a damaged bag; BagError -> 2."""
    reader = BagReader(args.bag)
    if reader.profile and reader.profile != 'ros2':
        raise BagError(f'{args.bag} has the MCAP profile {reader.profile!r}, not a ROS 2 bag')
    config, config_text = choose_config(reader, args.replay_config or args.config)
    print(f'replay of {args.bag} ({reader.message_count} messages; written by '
          f'{reader.library or "an unnamed library"}) with {config_text}', flush=True)
    if reader.truncation is not None:
        print(f'warning: {reader.truncation.describe(args.bag)}', file=sys.stderr, flush=True)
    result = replay(reader, config, estimate_topic=args.estimate_topic,
                    walking_topic=args.walking_topic, corrected_topic=args.corrected_topic,
                    touchdown_topic=args.touchdown_topic,
                    diagnostics_topic=args.diagnostics_topic,
                    events_topic=args.events_topic, use_events=not args.ignore_events)
    for topic, (count, reason) in sorted(reader.undecodable.items()):
        print(f'warning: {count} messages on {topic} could not be decoded (first: {reason})',
              file=sys.stderr)
    for line in summary_lines(result):
        print(line)
    os.makedirs(args.out, exist_ok=True)
    csv_path = os.path.join(args.out, 'replay.csv')
    write_csv(result, csv_path)
    written = [csv_path]
    if not args.no_plot:
        png = os.path.join(args.out, 'replay.png')
        plot(result, png, f'replay of {os.path.basename(args.bag)} ({config_text})')
        written.append(png)
    print(f'wrote {", ".join(written)} ({result.seconds:.1f} s, warm-up '
          f'{result.warm_up_s:.1f} s)')
    return EXIT_TRUNCATED if reader.truncation is not None else 0
