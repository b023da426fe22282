r"""Draw the RViz markers a demo recording holds (``~/markers``) as RViz shows them, side on.

Every ``visualization_msgs/MarkerArray`` of one run (by default the last in the bag) in
the x–z plane of its frame: the perceived μ (blue disc), its ±2σ band (translucent bar),
the planned z_exp (disc in the marker's colour: the predicted fall probability, green
to red, grey without a model) and the recommended swing apex (arrow) where one was
chosen. Only what the markers hold is drawn: positions, scales and colours.

Record and draw (from the repository root; the recording takes about a minute):

    ground-height-corrector --config doc/figures/markers_swing.yaml demo --steps 16 \
        --seed 4 --no-plot --record out/markers/demo.mcap
    python doc/figures/markers.py out/markers/demo.mcap doc/figures/rviz_markers.png
"""

import argparse
import collections

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from ground_height_corrector.bags.reader import BagReader  # noqa: E402
from ground_height_corrector.ros import markers as mk  # noqa: E402

TOPIC = '/ground_height_corrector/markers'


def runs(reader):
    """Return the recorded marker arrays run by run (a run starts where x goes back)."""
    out, last_x = [], None
    for record in reader.messages([TOPIC]):
        drawn = {m.ns: m for m in record.message.markers}
        x = drawn[mk.NS_PLAN].pose.position.x
        if last_x is None or x < last_x - 1e-6:
            out.append([])
        out[-1].append(drawn)
        last_x = x
    return out


def draw(run, path, title):
    """Side view of one run's markers."""
    fig, ax = plt.subplots(figsize=(9.0, 3.6))
    by_id = collections.OrderedDict()
    for drawn in run:                     # a re-estimate of a foothold replaces its markers
        by_id[drawn[mk.NS_PLAN].id] = drawn
    for drawn in by_id.values():
        mu, band, plan = drawn[mk.NS_MU], drawn[mk.NS_BAND], drawn[mk.NS_PLAN]
        x = plan.pose.position.x
        half = 0.5 * plan.scale.x
        low = band.pose.position.z - 0.5 * band.scale.z
        ax.add_patch(plt.Rectangle((x - 0.5 * band.scale.x, low), band.scale.x, band.scale.z,
                                   color=(band.color.r, band.color.g, band.color.b),
                                   alpha=band.color.a, lw=0, zorder=5))
        ax.plot([x - half, x + half], [mu.pose.position.z] * 2, lw=3, zorder=4,
                color=(mu.color.r, mu.color.g, mu.color.b), alpha=mu.color.a)
        color = (plan.color.r, plan.color.g, plan.color.b)
        ax.plot([x - half, x + half], [plan.pose.position.z] * 2, lw=3, color=color, zorder=4)
        apex = drawn.get(mk.NS_APEX)
        if apex is not None and apex.action == apex.ADD and len(apex.points) == 2:
            start, tip = apex.points
            ax.annotate('', xy=(tip.x, tip.z), xytext=(start.x, start.z),
                        arrowprops=dict(arrowstyle='->', color=color, lw=1.2))
    ax.plot([], [], lw=3, color=(0.2, 0.4, 1.0), label='perceived μ (±2σ band)')
    for p, text in ((0.0, 'z_exp, P_fall 0'), (0.25, 'P_fall 0.25'), (0.5, 'P_fall ≥ 0.5')):
        c = mk.risk_color(p)
        ax.plot([], [], lw=3, color=(c.r, c.g, c.b), label=text)
    ax.plot([], [], color='k', marker=r'$\uparrow$', lw=0, label='swing apex')
    ax.set_xlabel('x in the estimates\' frame [m]')
    ax.set_ylabel('z [m]')
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=5, loc='upper left', frameon=False)
    ax.autoscale_view()
    low, high = ax.get_ylim()
    ax.set_ylim(low, high + 0.3 * (high - low))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    """Draw one run of a bag's markers into a PNG."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('bag')
    parser.add_argument('png')
    parser.add_argument('--run', type=int, default=-1, help='which run (default: the last)')
    args = parser.parse_args(argv)
    recorded = runs(BagReader(args.bag))
    if not recorded:
        parser.error(f'{args.bag} holds no {TOPIC}')
    run = recorded[args.run]
    draw(run, args.png, f'{TOPIC} of one demo run ({len(run)} marker arrays), drawn '
                        'from the recording')
    print(f'wrote {args.png}: {len(run)} marker arrays of run {args.run} of {len(recorded)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
