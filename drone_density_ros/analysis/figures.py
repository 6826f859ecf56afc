"""PNG figures of a recorded run (matplotlib, Agg back-end: no display needed).

* :func:`plot_trajectories_3d`: the paths in 3-D with the safety spheres at the final positions
  and the airspace (box edges or sphere wireframe), like the paper's Figures 1 and 4-6;
* :func:`plot_separation`: every pairwise centre distance against time with the required
  separation r_k + r_l;
* :func:`plot_margins`: the smallest separation margin and boundary clearance, and the
  controller's solve time, against time.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..core.domain import Box, Domain, Sphere  # noqa: E402
from .run_metrics import RunAnalysis  # noqa: E402

__all__ = ['drone_color', 'plot_trajectories_3d', 'plot_separation', 'plot_margins', 'run_stats', 'write_figures', 'plots',
           'FIGURES']

FIGURES = ('trajectories_3d.png', 'separation.png', 'margins.png')
"""File names written by :func:`write_figures`."""

_PALETTE = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f', '#bcbd22', '#17becf')


def drone_color(i: int) -> str:
    """The colour of drone i (matplotlib's tab10 cycle), shared with the rerun views.

    Parameters
    ----------
    i : int
        Drone index.

    Returns
    -------
    str
        ``#rrggbb``.
    """
    return _PALETTE[i % len(_PALETTE)]


def _sphere_mesh(centre: np.ndarray, radius: float, n: int = 18):
    """x, y, z grids of a sphere surface [m]."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n // 2 + 1))
    return (centre[0] + radius * np.cos(u) * np.sin(v), centre[1] + radius * np.sin(u) * np.sin(v),
            centre[2] + radius * np.cos(v))


def _draw_domain(ax, domain: Domain | None) -> None:
    """Box edges or a sphere wireframe of the airspace."""
    if isinstance(domain, Box):
        lo, hi = domain.lo, domain.hi
        corners = np.array(list(itertools.product(*zip(lo, hi))))
        for a, b in itertools.combinations(range(8), 2):
            if np.count_nonzero(corners[a] != corners[b]) == 1:
                ax.plot(*zip(corners[a], corners[b]), color='0.4', lw=0.8)
    elif isinstance(domain, Sphere):
        x, y, z = _sphere_mesh(np.asarray(domain.center, float), float(domain.radius), 30)
        ax.plot_wireframe(x, y, z, color='0.6', lw=0.3)


def plot_trajectories_3d(run: RunAnalysis, path: str | os.PathLike) -> Path:
    """The drones' paths, start (o) and goal (x) markers, safety spheres at the final positions, the airspace.

    Parameters
    ----------
    run : RunAnalysis
        The analysed run.
    path : str or os.PathLike
        PNG file to write.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    traj = run.trajectory
    fig = plt.figure(figsize=(7, 6.5))
    ax = fig.add_subplot(projection='3d')
    for c, i in enumerate(traj.drone_ids):
        col = drone_color(i)
        p = traj.positions[:, c]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=col, lw=1.5, label=f'drone {i}')
        ax.scatter(*p[0], color=col, marker='o', s=18)
        x, y, z = _sphere_mesh(p[-1], float(run.radii[c]))
        ax.plot_surface(x, y, z, color=col, alpha=0.25, linewidth=0)
        if run.goals is not None:
            ax.scatter(*run.goals[c], color=col, marker='x', s=30)
    domain = run.scenario.domain if run.scenario is not None else None
    _draw_domain(ax, domain)
    if domain is not None:
        lo, hi = domain.bounding_box
    else:
        pts = traj.positions.reshape(-1, 3)
        lo, hi = pts.min(axis=0) - run.radii.max(), pts.max(axis=0) + run.radii.max()
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-6)))
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    m = run.metrics
    ax.set_title(f'{m.get("scenario") or Path(m["bag"]).name}: {m["outcome"]}, '
                 f'min separation {m["min_separation_m"]:.3f} m' if m.get('min_separation_m') is not None else m['outcome'])
    ax.legend(loc='upper left', fontsize=8)
    return _save(fig, path)


def plot_separation(run: RunAnalysis, path: str | os.PathLike) -> Path:
    """Pairwise centre distance ||p_k - p_l|| against time, with the required separation r_k + r_l.

    Parameters
    ----------
    run : RunAnalysis
        The analysed run.
    path : str or os.PathLike
        PNG file to write.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    t = run.trajectory.times_s
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ids = run.trajectory.drone_ids
    col = {i: c for c, i in enumerate(ids)}
    required = set()
    for p, (a, b) in enumerate(run.pairs):
        ax.plot(t, run.pair_distances[:, p], lw=1.0, color=drone_color(p), label=f'{a}-{b}' if len(run.pairs) <= 12 else None)
        required.add(round(float(run.radii[col[a]] + run.radii[col[b]]), 9))
    for r in sorted(required):
        ax.axhline(r, color='k', ls='--', lw=1.2)
        ax.annotate(f'r_k + r_l = {r:g} m', (t[0], r), textcoords='offset points', xytext=(4, 4), fontsize=8)
    for ev in run.metrics.get('violations', []):
        ax.axvspan(ev['start_s'], ev['end_s'] + run.trajectory.dt, color='red', alpha=0.2)
    ax.set_xlabel('time [s]')
    ax.set_ylabel('centre distance [m]')
    ax.set_title('pairwise separation')
    if run.pairs and len(run.pairs) <= 12:
        ax.legend(ncol=4, fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_margins(run: RunAnalysis, path: str | os.PathLike) -> Path:
    """Smallest separation margin and boundary clearance [m], and the MPC solve time [ms], against time.

    Parameters
    ----------
    run : RunAnalysis
        The analysed run.
    path : str or os.PathLike
        PNG file to write.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    tab = run.margins
    t = tab['t_s']
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    if 'min_margin_m' in tab:
        ax1.plot(t, tab['min_margin_m'], label='min separation margin ||p_k - p_l|| - (r_k + r_l)')
    if 'boundary_clearance_m' in tab:
        ax1.plot(t, tab['boundary_clearance_m'], label='min boundary clearance - r')
    if 'monitor_min_margin_m' in tab:
        ax1.plot(t, tab['monitor_min_margin_m'], ls=':', label='monitor: min_margin_m')
    ax1.axhline(0.0, color='k', lw=0.8)
    ax1.set_ylabel('margin [m]')
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    stats = [s for s in run_stats(run) if isinstance(s.get('solve_time_ms'), (int, float))]
    if stats:
        ax2.plot([s['t'] for s in stats], [s['solve_time_ms'] for s in stats], color='tab:purple', lw=1.0)
        fb = [s for s in stats if s.get('fallback')]
        if fb:
            ax2.scatter([s['t'] for s in fb], [s['solve_time_ms'] for s in fb], color='red', s=12, label='fallback')
            ax2.legend(fontsize=8)
    elif 'solve_time_ms' in tab:
        ax2.plot(t, tab['solve_time_ms'], color='tab:purple', lw=1.0)
    else:
        ax2.text(0.5, 0.5, 'no solve times in the bag', ha='center', va='center', transform=ax2.transAxes)
    ax2.set_ylabel('solve time [ms]')
    ax2.set_xlabel('time [s]')
    ax2.grid(alpha=0.3)
    return _save(fig, path)


def run_stats(run: RunAnalysis) -> list[dict]:
    """The coordinator stats kept on the run (empty if the bag had none).

    Parameters
    ----------
    run : RunAnalysis
        The analysed run.

    Returns
    -------
    list of dict
        ``/coordinator/stats`` objects with a numeric ``t``.
    """
    return [s for s in run.stats if isinstance(s.get('t'), (int, float))]


def write_figures(run: RunAnalysis, folder: str | os.PathLike) -> list[Path]:
    """Write the three figures of :data:`FIGURES` into ``folder``.

    Parameters
    ----------
    run : RunAnalysis
        The analysed run.
    folder : str or os.PathLike
        Output folder (must exist).

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    folder = Path(folder)
    return [plot(run, folder / name) for name, plot in plots().items()]


def plots() -> dict:
    """``{file name: plot(run, path)}`` of the figures of :data:`FIGURES`."""
    return dict(zip(FIGURES, (plot_trajectories_3d, plot_separation, plot_margins)))


def _save(fig, path) -> Path:
    """Save and close a figure (closed also when saving fails)."""
    path = Path(path)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)
    return path
