"""``ros2 run drone_density_ros analyze BAG [--out DIR] [--scenario FILE]``: the paper's metrics of a recorded run.

Works on the bag alone, without a ROS graph. Writes into DIR (default ``<BAG>_analysis``):

* ``metrics.json``: outcome (and where it came from), time to goal, MPC steps, min separation
  and margin (which pair, when), every separation violation (pair, time span, depth), pairwise
  distances, step distance, jerk, solve-time mean / p95 / max, fallbacks, boundary clearance,
  the recorded monitor minima and the message count of every topic;
* ``runs.csv``: one row with the paper's per-run metrics; ``margins.csv``: margins over time;
* ``trajectories_3d.png``, ``separation.png``, ``margins.png``; ``recording.rrd`` (rerun).

Safety radii, airspace and goals come from ``--scenario``, else from the scenario the recorder
stored in the bag. Every file is written atomically (a temporary file beside it, then a rename). Exit
status: 0 done, 2 bad input (one line on stderr), 3 the analysis finished and its summary is on stdout
but some files could not be written (a full disk, a read-only or vanished folder; nothing half-written
is left; one line on stderr says which).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from ..analysis.bag_data import load_bag
from ..analysis.run_metrics import RUN_COLUMNS, AnalysisError, analyze_run
from ..core.scenario import load_scenario
from ..io import BagReadError
from .common import OUTPUT_FAULT, OneLineParser, cli_main, to_jsonable
from .common import write_outputs as write_files

__all__ = ['build_parser', 'default_out', 'write_outputs', 'main', 'entry']


def build_parser() -> argparse.ArgumentParser:
    """The command-line options of ``analyze``."""
    p = OneLineParser(
        prog='analyze', description=__doc__.split('\n\n')[0].replace('``', ''),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  analyze bags/run1                                  # -> bags/run1_analysis/\n'
               '  analyze bags/run1 --out out/run1 --scenario config/paper_cube5_n4.yaml\n'
               '  analyze bags/run1 --json --no-rrd --no-figures      # metrics on stdout only\n'
               'a truncated bag: bag_check bags/run1 --recover bags/run1_fixed, then analyze bags/run1_fixed\n'
               'exit status: 0 done, 2 bad input, 3 the analysis finished (summary on stdout) but files could not '
               'be written')
    p.add_argument('bag', help='bag folder (with metadata.yaml) or .mcap file')
    p.add_argument('--out', metavar='DIR', help='output folder (default: <BAG>_analysis next to the bag)')
    p.add_argument('--scenario', metavar='FILE', help="the run's scenario YAML (default: the one stored in the bag)")
    p.add_argument('--no-figures', action='store_true', help='do not write the PNG figures')
    p.add_argument('--no-rrd', action='store_true', help='do not write recording.rrd')
    p.add_argument('--json', action='store_true', help='print metrics.json on stdout')
    return p


def default_out(bag: str | Path) -> Path:
    """``<bag>_analysis`` beside the bag folder (or beside the ``.mcap`` file, without its suffix)."""
    bag = Path(bag)
    stem = bag.with_suffix('') if bag.suffix == '.mcap' else bag
    return stem.parent / f'{stem.name}_analysis'


def _csv_value(v) -> str:
    """A CSV cell: empty for None / NaN, compact repr for floats."""
    if v is None:
        return ''
    if isinstance(v, (float, np.floating)):
        return '' if not np.isfinite(v) else repr(float(v))
    if isinstance(v, (list, tuple)):
        return json.dumps(to_jsonable(v))
    return str(v)


def _csv_text(header, rows) -> str:
    buf = io.StringIO(newline='')
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


def write_outputs(run, data, out: Path, figures: bool = True, rrd: bool = True) -> str | None:
    """Write metrics.json, runs.csv, margins.csv and (optionally) the figures and recording.rrd, each atomically.

    Parameters
    ----------
    run : RunAnalysis
        From :func:`~drone_density_ros.analysis.run_metrics.analyze_run`.
    data : BagData
        The loaded bag.
    out : pathlib.Path
        Output folder (created).
    figures, rrd : bool
        Also write the PNGs / the rerun file.

    Returns
    -------
    str or None
        None when every file was written, else one line naming the missing files and why
        (:func:`.common.write_outputs`).
    """
    m = run.metrics
    row = dict(m, violations=m['violation_samples'])
    cols = list(run.margins)
    margins = ([_csv_value(run.margins[c][k].item() if hasattr(run.margins[c][k], 'item') else run.margins[c][k])
                for c in cols] for k in range(len(run.margins['t_s'])))
    files = {'metrics.json': json.dumps(to_jsonable(m), indent=2) + '\n',
             'runs.csv': _csv_text(RUN_COLUMNS, [[_csv_value(row.get(c)) for c in RUN_COLUMNS]]),
             'margins.csv': _csv_text(cols, margins)}
    if figures:
        from ..analysis.figures import plots   # matplotlib: imported only when needed (fast errors)

        files.update({name: (lambda path, plot=plot: plot(run, path)) for name, plot in plots().items()})
    if rrd:
        from ..analysis.rerun_export import export_run

        files['recording.rrd'] = lambda path: export_run(run, data, path)
    return write_files(out, files)


@cli_main
def main(argv) -> int:
    """Run ``analyze``; returns the exit status."""
    args = build_parser().parse_args(argv)
    scenario = load_scenario(args.scenario) if args.scenario else None
    try:
        data = load_bag(args.bag)
        if scenario is None and data.scenario_error:
            print(f'warning: {data.scenario_error}', file=sys.stderr)
        run = analyze_run(data, scenario)
    except BagReadError as exc:
        print(f'error: analyze: {exc}', file=sys.stderr)
        return 2
    except AnalysisError as exc:
        print(f'error: analyze: {args.bag}: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else default_out(args.bag)
    lost = write_outputs(run, data, out, figures=not args.no_figures, rrd=not args.no_rrd)
    m = run.metrics
    if args.json:
        print(json.dumps(to_jsonable(m), indent=2))
    else:
        sep = 'n/a' if m['min_separation_m'] is None else (f"{m['min_separation_m']:.4f} m (margin "
                                                           f"{m['min_separation_margin_m']:+.3e} m, drones "
                                                           f"{m['min_separation_pair'][0]}-{m['min_separation_pair'][1]} "
                                                           f"at t = {m['min_separation_time_s']:.2f} s)")
        ttg = 'n/a' if m['time_to_goal_s'] is None else f"{m['time_to_goal_s']:.2f} s"
        print(f"{args.bag}: {m['n_drones']} drones, {m['samples']} samples over {m['sim_time_s']:.2f} s of sim time")
        print(f"outcome     {m['outcome']} (from {m['outcome_source']}), time to goal {ttg}, {m['steps']} MPC steps")
        print(f"separation  min {sep}; {len(m['violations'])} violations")
        if m['solve_time_ms_mean'] is not None:
            print(f"controller  solve time mean {m['solve_time_ms_mean']:.2f} ms, p95 {m['solve_time_ms_p95']:.2f} ms, "
                  f"max {m['solve_time_ms_max']:.2f} ms; fallbacks {m['fallbacks']}")
        if lost is None:
            print(f'wrote       {out}/ (metrics.json, runs.csv, margins.csv'
                  f'{"" if args.no_figures else ", figures"}{"" if args.no_rrd else ", recording.rrd"})')
    if lost:
        print(f'error: analyze: {lost}', file=sys.stderr)
        return OUTPUT_FAULT
    return 0


entry = main.entry
