"""Rerun (rerun-sdk 0.41) views of a run: the one definition used by the ``.rrd`` export and the live bridge.

Entities, all on the ``sim_time`` timeline (ROS time in seconds, ``set_time(..., duration=t)``):

* ``world/airspace``: the domain box (``Boxes3D``) or sphere (``Ellipsoids3D``), static;
* ``world/drones/drone_<i>``: the drone as a sphere of its safety radius (``Points3D`` radii);
* ``world/trails/drone_<i>``: the path flown so far (``LineStrips3D``);
* ``world/plans/drone_<i>``: the coordinator's predicted positions (``LineStrips3D`` + points);
* ``world/goals/drone_<i>``: the goal (``Points3D``);
* ``separation/*``, ``margins/*``, ``monitor/*``, ``solver/*``: scalar time series (``Scalars``).

Rerun draws TFMessage and PoseStamped from an MCAP itself but not Odometry or MarkerArray; this
module converts the drone states, plans and margins into rerun archetypes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..core.domain import Box, Domain, Sphere
from .bag_data import BagData
from .figures import drone_color
from .run_metrics import RunAnalysis

__all__ = ['APP_ID', 'TIMELINE', 'new_recording', 'blueprint', 'set_sim_time', 'drone_rgb', 'log_domain', 'log_goal',
           'log_drone', 'log_trail', 'log_plan', 'log_scalar', 'log_series_styles', 'decimate', 'export_run']

APP_ID = 'drone_density_ros'
TIMELINE = 'sim_time'
MAX_TRAIL_POINTS = 200
"""Trails longer than this are decimated (evenly, keeping the newest point)."""


def new_recording(recording_id: str | None = None) -> rr.RecordingStream:
    """A recording stream of this package (not the global one, so several can coexist).

    Parameters
    ----------
    recording_id : str, optional
        Rerun recording id (default: a fresh one).

    Returns
    -------
    rerun.RecordingStream
        Not connected to any sink yet (call ``save``, ``spawn`` or ``serve_grpc`` on it).
    """
    return rr.RecordingStream(APP_ID, recording_id=recording_id)


def blueprint() -> rrb.Blueprint:
    """The layout: the 3-D airspace left, separation / margins / solver time series right.

    Returns
    -------
    rerun.blueprint.Blueprint
        Side panels collapsed, so the views fill the window.
    """
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin='world', name='airspace'),
            rrb.Vertical(rrb.TimeSeriesView(origin='separation', name='separation [m]'),
                         rrb.TimeSeriesView(origin='margins', name='margins [m]'),
                         rrb.TimeSeriesView(origin='monitor', name='monitor'),
                         rrb.TimeSeriesView(origin='solver', name='solve time [ms]')),
            column_shares=[3, 2]),
        collapse_panels=True)


def set_sim_time(rec: rr.RecordingStream, t: float) -> None:
    """Set the ``sim_time`` timeline of ``rec`` to t [s of ROS time]."""
    rec.set_time(TIMELINE, duration=float(t))


def drone_rgb(i: int) -> list[int]:
    """RGB colour [0-255] of drone i (the figures' colour)."""
    h = drone_color(i).lstrip('#')
    return [int(h[k:k + 2], 16) for k in (0, 2, 4)]


def log_domain(rec: rr.RecordingStream, domain: Domain | None) -> None:
    """Log the airspace as a static wireframe box or sphere (nothing for ``None``).

    Parameters
    ----------
    rec : rerun.RecordingStream
        Target recording.
    domain : Domain or None
        The airspace [m; world].
    """
    if isinstance(domain, Box):
        rec.log('world/airspace', rr.Boxes3D(mins=[domain.lo.tolist()], sizes=[domain.sides.tolist()],
                                             colors=[[150, 150, 150]], labels=['airspace']), static=True)
    elif isinstance(domain, Sphere):
        r = float(domain.radius)
        rec.log('world/airspace', rr.Ellipsoids3D(centers=[np.asarray(domain.center, float).tolist()], half_sizes=[[r, r, r]],
                                                  colors=[[150, 150, 150]], fill_mode='MajorWireframe'), static=True)


def log_goal(rec: rr.RecordingStream, i: int, goal, t: float | None = None) -> None:
    """Log drone i's goal [m] (static without a time, else at sim time t [s])."""
    if t is not None:
        set_sim_time(rec, t)
    rec.log(f'world/goals/drone_{i}', rr.Points3D([np.asarray(goal, float).tolist()], radii=[0.08], colors=[drone_rgb(i)],
                                                   labels=[f'goal {i}']), static=t is None)


def log_drone(rec: rr.RecordingStream, t: float, i: int, position, radius: float) -> None:
    """Log drone i at sim time t [s] as a sphere of its safety radius.

    Parameters
    ----------
    rec : rerun.RecordingStream
        Target recording.
    t : float
        Sim time [s].
    i : int
        Drone index.
    position : array-like (3,)
        Position [m; world].
    radius : float
        Safety radius r_i [m].
    """
    set_sim_time(rec, t)
    rec.log(f'world/drones/drone_{i}', rr.Points3D([np.asarray(position, float).tolist()], radii=[float(radius)],
                                                    colors=[drone_rgb(i)], labels=[f'drone {i}']))


def decimate(points: np.ndarray, max_points: int = MAX_TRAIL_POINTS) -> np.ndarray:
    """At most ``max_points`` evenly chosen rows of ``points``, always including the first and the last."""
    points = np.asarray(points, float)
    if len(points) <= max_points:
        return points
    idx = np.unique(np.linspace(0, len(points) - 1, max_points).round().astype(int))
    return points[idx]


def log_trail(rec: rr.RecordingStream, t: float, i: int, points) -> None:
    """Log the path of drone i flown up to sim time t [s] (positions (K, 3) [m], decimated)."""
    pts = decimate(points)
    if len(pts) < 2:
        return
    set_sim_time(rec, t)
    rec.log(f'world/trails/drone_{i}', rr.LineStrips3D([pts.tolist()], radii=[0.02], colors=[drone_rgb(i)]))


def log_plan(rec: rr.RecordingStream, t: float, i: int, points) -> None:
    """Log the coordinator's predicted positions (H+1, 3) [m] of drone i, computed at sim time t [s]."""
    pts = np.asarray(points, float).reshape(-1, 3)
    set_sim_time(rec, t)
    col = drone_rgb(i)
    rec.log(f'world/plans/drone_{i}', rr.LineStrips3D([pts.tolist()], radii=[0.035], colors=[col + [160]]),
            rr.Points3D(pts.tolist(), radii=[0.05], colors=[col + [160]]))


def log_scalar(rec: rr.RecordingStream, t: float, name: str, value: float) -> None:
    """Log one sample of a scalar series ``name`` (e.g. ``margins/min_margin_m``) at sim time t [s]."""
    if value is None or not np.isfinite(value):
        return
    set_sim_time(rec, t)
    rec.log(name, rr.Scalars(float(value)))


_STYLES = {
    'separation/min_distance_m': ('min centre distance', [31, 119, 180]),
    'separation/required_m': ('r_k + r_l (closest pair)', [0, 0, 0]),
    'margins/min_margin_m': ('min separation margin', [214, 39, 40]),
    'margins/boundary_clearance_m': ('min boundary clearance', [44, 160, 44]),
    'solver/solve_time_ms': ('MPC solve time', [148, 103, 189]),
}


def log_series_styles(rec: rr.RecordingStream) -> None:
    """Static names and colours of the scalar series (legends)."""
    for path, (label, color) in _STYLES.items():
        rec.log(path, rr.SeriesLines(names=[label], colors=[color]), static=True)


def export_run(run: RunAnalysis, data: BagData, path: str | os.PathLike) -> Path:
    """Write a run as an ``.rrd`` file (headless): drones, trails, plans, goals, airspace, margins, solve times.

    Parameters
    ----------
    run : RunAnalysis
        The analysed run (trajectory on its grid, radii, margins table).
    data : BagData
        The bag (plans, goals, monitor series, stats at their own times).
    path : str or os.PathLike
        The ``.rrd`` file.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    path = Path(path)
    rec = new_recording()
    rec.save(path, default_blueprint=blueprint())
    try:
        log_series_styles(rec)
        log_domain(rec, run.scenario.domain if run.scenario is not None else None)
        traj = run.trajectory
        for c, i in enumerate(traj.drone_ids):
            if i in data.goals:
                for tg, g in zip(data.goals[i].times_s, data.goals[i].positions):
                    log_goal(rec, i, g, float(tg))
            elif run.goals is not None:
                log_goal(rec, i, run.goals[c])
        for k, t in enumerate(traj.times_s):
            for c, i in enumerate(traj.drone_ids):
                log_drone(rec, t, i, traj.positions[k, c], run.radii[c])
                log_trail(rec, t, i, traj.positions[:k + 1, c])
        for name in ('min_distance_m', 'required_separation_m'):
            if name in run.margins:
                target = 'separation/required_m' if name == 'required_separation_m' else f'separation/{name}'
                for t, v in zip(traj.times_s, run.margins[name]):
                    log_scalar(rec, t, target, v)
        for name in ('min_margin_m', 'boundary_clearance_m'):
            if name in run.margins:
                for t, v in zip(traj.times_s, run.margins[name]):
                    log_scalar(rec, t, f'margins/{name}', v)
        for i, plans in data.plans.items():
            for tp, pts in zip(plans.times_s, plans.positions):
                log_plan(rec, float(tp), i, pts)
        for name, series in data.monitor.items():
            for t, v in zip(series.times_s, series.values):
                log_scalar(rec, float(t), f'monitor/{name}', v)
        for s in run.stats:
            if isinstance(s.get('t'), (int, float)) and isinstance(s.get('solve_time_ms'), (int, float)):
                log_scalar(rec, float(s['t']), 'solver/solve_time_ms', s['solve_time_ms'])
        if not run.stats and data.solve_time_ms is not None:
            for t, v in zip(data.solve_time_ms.times_s, data.solve_time_ms.values):
                log_scalar(rec, float(t), 'solver/solve_time_ms', v)
    finally:
        rec.flush()
        rec.disconnect()
    return path
