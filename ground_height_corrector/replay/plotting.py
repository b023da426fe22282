"""The replay's figure: heights, offsets and touchdown residuals per accepted estimate."""

from __future__ import annotations

import numpy as np

from ground_height_corrector.replay.rows import ReplayResult


def plot(result: ReplayResult, path: str, title: str) -> None:
    """Heights, offsets (recorded and replayed, mismatches marked) and touchdown residuals."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    rows = result.rows
    index = np.arange(len(rows))
    mu = np.array([r.mu for r in rows])
    replayed = np.array([r.z_exp for r in rows])
    recorded = np.array([r.recorded for r in rows])
    fig, (ax0, ax1, ax2) = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True,
                                        height_ratios=[1.2, 1.0, 0.8])
    ax0.plot(index, 1e3 * mu, '.', ms=2, color='tab:blue', label='perceived μ')
    ax0.plot(index, 1e3 * replayed, 'x', ms=3, color='tab:orange', label='replayed z_exp')
    ax0.set_ylabel('height [mm]')
    ax0.legend(fontsize=8)
    ax0.set_title(title, fontsize=9)
    ax1.plot(index, 1e3 * (replayed - mu), '-', lw=0.8, color='tab:orange',
             label='replayed z_exp − μ')
    ax1.plot(index, 1e3 * (recorded - mu), '.', ms=2, color='k', label='recorded answer − μ')
    for status, color in (('fallback', 'tab:purple'), ('differs', 'tab:red')):
        sel = np.array([r.status == status for r in rows], dtype=bool)
        if sel.any():
            ax1.plot(index[sel], 1e3 * (recorded[sel] - mu[sel]), 'o', mfc='none',
                     color=color, label=f'recorded: {status} ({int(sel.sum())})')
    ax1.set_ylabel('offset [mm]')
    ax1.legend(fontsize=8)
    residual = np.array([r.residual for r in rows])
    if np.isfinite(residual).any():
        ax2.plot(index, 1e3 * residual, '.', ms=3, color='tab:green',
                 label='touchdown − μ')
        ax2.legend(fontsize=8)
    else:
        ax2.text(0.5, 0.5, 'no touchdowns in the bag', ha='center', va='center',
                 transform=ax2.transAxes, color='0.4')
    ax2.set_ylabel('sensor error [mm]')
    ax2.set_xlabel('accepted estimate #')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
