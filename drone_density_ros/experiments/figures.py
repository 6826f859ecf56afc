"""Figures of the experiments (matplotlib, Agg, PNG): the layouts of the paper's Figures 2, 3 and 7.

Every function takes already aggregated numbers and a path; nothing here reads runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..io.atomic import atomic_path

__all__ = ['plot_heatmap_grid', 'plot_vs_horizon', 'plot_validation', 'plot_table_match', 'HEATMAP_PANELS']

#: Panels of the Figure 2 layout: (metric key, title, True when larger is better).
HEATMAP_PANELS = (
    ('success_rate', 'success rate', True),
    ('wall_time_s', 'wall time [s] (median)', False),
    ('min_separation_m', 'min distance [m] (mean)', True),
    ('max_distance_m', 'max distance [m] (mean)', False),
    ('mean_pairwise_distance_m', 'mean pairwise distance [m]', True),
    ('mean_step_distance_m', 'mean step distance [m]', True),
    ('jerk_integral_m2ps5', 'jerk integral [m^2/s^5] (median)', False),
    ('steps', 'MPC steps (median)', False),
    ('placeable_runs', 'runs (placeable)', True),
)


def _pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path) -> None:
    """Save atomically (temporary file + rename), metadata without version or date."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path, fsync=False) as tmp:
            fig.savefig(tmp, dpi=110, metadata={'Software': None})
    finally:
        fig.clf()
        _pyplot().close(fig)


def _cell_text(v: float) -> str:
    if not math.isfinite(v):
        return ''
    a = abs(v)
    if a >= 100 or (v == int(v) and a >= 1):             # counts and large values without decimals
        return f'{v:.0f}'
    if a >= 10:
        return f'{v:.1f}'
    return f'{v:.2f}'


def plot_heatmap_grid(grids: dict[str, np.ndarray], horizons: Sequence[int], counts: Sequence[int], path: str | Path,
                      title: str) -> None:
    """Figure 2 layout: one heatmap per metric over horizon H (x) and drone count N (y).

    Parameters
    ----------
    grids : dict
        Metric key of :data:`HEATMAP_PANELS` -> array (len(counts), len(horizons)); NaN = no run.
    horizons, counts : sequences of int
        Column (H [steps]) and row (N) labels.
    path : str or Path
        PNG file.
    title : str
        Figure title.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(3, 3, figsize=(3.6 * 3 + 1, 2.9 * 3 + 0.8), squeeze=False)
    for ax, (key, label, larger_better) in zip(axes.ravel(), HEATMAP_PANELS):
        z = np.asarray(grids.get(key, np.full((len(counts), len(horizons)), np.nan)), float)
        masked = np.ma.masked_invalid(z)
        cmap = plt.get_cmap('viridis_r' if larger_better else 'viridis').copy()
        cmap.set_bad('#dddddd')
        finite = z[np.isfinite(z)]
        vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        if key == 'success_rate':
            vmin, vmax = 0.0, 1.0
        if vmax - vmin <= 1e-6 * max(1.0, abs(vmax)):
            vmin, vmax = vmin - 0.5, vmax + 0.5
        im = ax.imshow(masked, origin='lower', aspect='auto', cmap=cmap, vmin=vmin, vmax=vmax)
        for i in range(z.shape[0]):
            for j in range(z.shape[1]):
                if math.isfinite(z[i, j]):
                    frac = (z[i, j] - vmin) / (vmax - vmin)
                    dark = frac > 0.5 if larger_better else frac < 0.5
                    ax.text(j, i, _cell_text(z[i, j]), ha='center', va='center', fontsize=6.5,
                            color='white' if dark else 'black')
        ax.set_xticks(range(len(horizons)), [str(h) for h in horizons], fontsize=7)
        ax.set_yticks(range(len(counts)), [str(n) for n in counts], fontsize=7)
        ax.set_xlabel('horizon H [steps]', fontsize=8)
        ax.set_ylabel('drones N', fontsize=8)
        ax.set_title(label, fontsize=9)
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        cb.formatter.set_useOffset(False)
        cb.update_ticks()
        cb.ax.tick_params(labelsize=6)
    fig.suptitle(title + '\n(darker = more favourable; grey = no placeable run)', fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_vs_horizon(series: dict[int, dict[str, list]], path: str | Path, title: str) -> None:
    """Figure 3 layout: computing time and jerk vs horizon, one line per drone count.

    Parameters
    ----------
    series : dict
        N -> {'h': [...], 'step_ms': [...], 'jerk': [...], 'solved': [bool, ...]}; hollow
        markers where the majority of runs did not reach their goals.
    path : str or Path
        PNG file.
    title : str
        Figure title.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    cmap = plt.get_cmap('plasma')
    ns = sorted(series)
    for k, n in enumerate(ns):
        s = series[n]
        color = cmap(k / max(1, len(ns) - 1) * 0.85)
        for ax, key in zip(axes, ('step_ms', 'jerk')):
            ax.plot(s['h'], s[key], '-', color=color, lw=1.2, label=f'N = {n}')
            for h, y, ok in zip(s['h'], s[key], s['solved']):
                ax.plot([h], [y], 'o', ms=5, color=color, mfc=color if ok else 'white')
    axes[0].set_ylabel('controller step time [ms] (median)')
    axes[1].set_ylabel('jerk integral [m^2/s^5] (median)')
    hs = sorted({h for s in series.values() for h in s['h']})
    for ax in axes:
        ax.set_xticks(hs, [str(h) for h in hs])
        ax.set_xlabel('horizon H [steps]')
        ax.set_yscale('log')
        ax.grid(True, which='both', alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle(title + '\n(filled: majority of runs reached the goals; hollow: not)', fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_validation(panels: list[dict], path: str | Path,
                    title: str = 'Analytic jamming numbers vs drones resolved (hatched: our ladder hit its cap)') -> None:
    """Figure 7 layout: per configuration, analytic jamming numbers, the paper's counts and ours.

    Parameters
    ----------
    panels : list of dict
        One per domain: {'title': str, 'labels': [...], 'bars': {name: [values]}, 'capped': [bool]}, optionally
        'capped_bars': {name: [bool]}. NaN values leave a gap; ``capped`` marks our counts that hit the ladder's cap
        (every "ours" series alike), ``capped_bars`` per series.
    path : str or Path
        PNG file.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.6), squeeze=False)
    colors = ['#40b0a6', '#9fd8d2', '#bbbbbb', '#777777', '#7b3294', '#e08214', '#b35806']
    for ax, panel in zip(axes.ravel(), panels):
        names = list(panel['bars'])
        x = np.arange(len(panel['labels']))
        w = 0.8 / len(names)
        for k, name in enumerate(names):
            vals = np.asarray(panel['bars'][name], float)
            bars = ax.bar(x + (k - (len(names) - 1) / 2) * w, np.nan_to_num(vals, nan=0.0), w, label=name,
                          color=colors[k % len(colors)], edgecolor='black', linewidth=0.4)
            for b, v in zip(bars, vals):
                if math.isfinite(v):
                    text = f'{v:.0f}' if v == int(v) else (f'{v:.2f}' if v < 1 else f'{v:.1f}')
                    ax.text(b.get_x() + b.get_width() / 2, b.get_height(), text, ha='center', va='bottom', fontsize=6)
            if name.startswith('ours'):
                for b, capped in zip(bars, panel.get('capped_bars', {}).get(name, panel.get('capped', []))):
                    if capped:
                        b.set_hatch('//')
        ax.set_xticks(x, panel['labels'], fontsize=7, rotation=20)
        ax.set_ylabel('drones')
        ax.set_ylim(bottom=0)
        ax.set_title(panel['title'], fontsize=9)
        ax.grid(True, axis='y', alpha=0.3)
    axes.ravel()[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(fig, path)


def plot_table_match(rows: list[dict], path: str | Path) -> None:
    """Computed vs printed N_dyn_jam of Tables 1-2 (identity line), with Definition 2's values."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 5))
    tab = [r for r in rows if r['quantity'] == 'n_dyn_jam_tables' and r['printed'] and r['source'].startswith('Table')]
    d2 = {(r['source'], r['radius_m'], r['u_max_mps2'], r['v_max_mps']): r['computed'] for r in rows
          if r['quantity'] == 'n_dyn_jam_definition2'}
    xs = [float(r['printed']) for r in tab]
    ax.plot(xs, [r['computed'] for r in tab], 'o', color='#40b0a6', label='delta3, rho_dyn_jam (tables)')
    ax.plot(xs, [d2[(r['source'], r['radius_m'], r['u_max_mps2'], r['v_max_mps'])] for r in tab], 's', ms=4,
            color='#7b3294', label='theta3, rho_dyn (Definition 2)')
    lo, hi = 0.05, 200
    ax.plot([lo, hi], [lo, hi], 'k-', lw=0.6)
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xlim(lo, hi)
    ax.set_ylim(1e-3, hi)
    ax.set_xlabel('printed N_dyn_jam (Tables 1-2)')
    ax.set_ylabel('computed')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title('Tables 1-2: computed vs printed', fontsize=10)
    fig.tight_layout()
    _save(fig, path)
