"""What an executor process runs: one placement probe or one closed-loop run.

Both functions take plain data (a :class:`~.spec.RunSpec`), never raise, and return a
plain JSON-ready dict, so they work the same on a local process pool and on Dask workers
(which must have ``drone_density_ros`` importable).

Result fields of :func:`execute` (``outcome`` is one of ``reached``, ``deadlock``,
``infeasible``, ``time_limit`` -- the engine's classification in *simulated* time --,
``not_placeable`` when the generator cannot place the drones, or ``error`` when the run
crashed): the engine summary (``steps``, ``sim_time_s``, ``time_to_goal_s``,
``wall_time_s``, ``step_ms_median``, ``step_ms_mean``, ``step_ms_p95``, distances [m],
``jerk_integral_m2ps5`` ...), plus ``conflict_degree_t0``, the max degree Delta(G) of the
conflict graph of Section 4.5 at t = 0, and with a coordination layer its plans, failed plans,
stalled flights, planning wall time [s] and last reason.
"""

from __future__ import annotations

import json
import math
import time
import traceback

from .spec import RunSpec

__all__ = ['execute', 'preload', 'worker_code_version', 'RESULT_FIELDS', 'OUTCOMES_ALL', 'NOT_PLACEABLE', 'ERROR']

NOT_PLACEABLE = 'not_placeable'
ERROR = 'error'
OUTCOMES_ALL = ('reached', 'unreachable', 'deadlock', 'infeasible', 'time_limit', NOT_PLACEABLE, ERROR)
"""Every outcome a run record can carry, in report order."""

RESULT_FIELDS = (
    'outcome', 'n_placed', 'steps', 'sim_time_s', 'time_to_goal_s', 'wall_time_s', 'step_ms_median', 'step_ms_mean',
    'step_ms_p95', 'step_ms_max', 'min_separation_m', 'min_separation_margin_m', 'max_distance_m',
    'mean_pairwise_distance_m', 'mean_step_distance_m', 'jerk_integral_m2ps5', 'jerk_mean_mps3', 'fallbacks',
    'violations', 'accel_clamps', 'speed_clamps', 'final_goal_distance_max_m', 'conflict_degree_t0',
    'coordination_plans', 'coordination_failed_plans', 'coordination_stalls', 'coordination_plan_s',
    'coordination_reason', 'unreachable_reason', 'error',
    'min_separation_margin_ct_m', 'min_clearance_margin_ct_m', 'airspace_violations',
    'uncertainty_z_p', 'uncertainty_z_v', 'uncertainty_c_max', 'uncertainty_deviation_max_m',
    'uncertainty_estimate_error_max_m', 'uncertainty_disturbance_max_mps2', 'uncertainty_tube_exceeded',
    'uncertainty_drone_arrival_s', 'wave_hops', 'wave_onset_s', 'wave_delay_s', 'wave_unperturbed_outcome',
    'same_run_as',
)
"""Columns of a run result, in ``runs.csv`` order (``coordination_*``: the layer's account of the run,
:func:`..core.engine.coordination_record`, empty without a layer; ``uncertainty_*``: under an ``uncertainty:``
section, :func:`..core.engine.uncertainty_record`, lists as JSON text; ``wave_*``: a ``wave`` run's per-drone hops,
onset and delay (JSON) and its unperturbed twin's outcome; ``same_run_as``: the cache key of the layer's run
this MPC run is, not flown again, :func:`.controllers.mpc_twin_result`)."""


def _clean(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, 'item'):  # numpy scalar
        return _clean(value.item())
    return value


def preload() -> str:
    """Import the whole simulation stack and return the code version it was hashed as.

    Called in the driver before a local pool forks its workers, so the workers run exactly
    the core whose hash is in the run keys even if ``core/*.py`` is edited during the sweep.
    """
    from ..core import engine, mpc, scenario  # noqa: F401
    from .spec import code_version

    return code_version()


def worker_code_version() -> str:
    """The code version a (Dask) worker would compute: checked against the driver's before a sweep."""
    from .spec import code_version

    return code_version()


def execute(spec: RunSpec) -> dict:
    """Run one spec and return its result record (see the module docstring); never raises."""
    t0 = time.perf_counter()
    try:
        from ..core.config_checks import ConfigError
        try:
            from ..core.scenario import scenario_from_dict
            sc = scenario_from_dict(spec.scenario)
        except ConfigError as exc:
            return {'outcome': NOT_PLACEABLE, 'n_placed': 0, 'wall_time_s': time.perf_counter() - t0,
                    'error': str(exc)}
        if spec.kind == 'probe':
            return {'outcome': 'placeable', 'n_placed': sc.n, 'wall_time_s': time.perf_counter() - t0}
        if spec.kind == 'wave':
            return _wave(sc)
        return _simulate(sc)
    except Exception as exc:  # a crash of the core: reported, never cached
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return {'outcome': ERROR, 'wall_time_s': time.perf_counter() - t0, 'error': last}


def _simulate(sc, result=None) -> dict:
    from ..core import bounds as B
    from ..core.engine import simulate

    degree = B.max_degree(B.conflict_graph(sc.starts, sc.goals, sc.radii, sc.v_max, sc.mpc.horizon, sc.dt))
    summary = (result if result is not None else simulate(sc)).summary()
    summary.update({f'coordination_{k}': v for k, v in (summary.get('coordination') or {}).items()})
    unc = summary.get('uncertainty') or {}
    summary.update({f'uncertainty_{k}': v for k, v in (unc.get('tube') or {}).items()})
    summary.update({f'uncertainty_{k}': v for k, v in unc.items() if k != 'tube'})
    if 'uncertainty_drone_arrival_s' in summary:
        summary['uncertainty_drone_arrival_s'] = json.dumps(summary['uncertainty_drone_arrival_s'])
    out = {k: _clean(summary.get(k)) for k in RESULT_FIELDS if k in summary}
    out.update(n_placed=sc.n, conflict_degree_t0=int(degree), error=None)
    return out


def _wave(sc) -> dict:
    from ..core.uncertainty.wave import perturbation_response

    r = perturbation_response(sc)
    out = _simulate(sc, r['pulsed'])
    out.update(wave_hops=json.dumps(r['hops']), wave_onset_s=json.dumps(r['onset_s']),
               wave_delay_s=json.dumps(r['delay_s']), wave_unperturbed_outcome=r['unperturbed'].outcome,
               wall_time_s=out.get('wall_time_s', 0.0) + r['unperturbed'].wall_time_s)
    return out
