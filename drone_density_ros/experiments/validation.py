"""Experiment ``validation``: Figure 7 (Section 5.3.2), how many drones the controller resolves.

Configurations: the five [0,8]^3 ones of Figure 7a (r_s = 1 m, MPC weights Qp = 6, R = 1)
and the six [0,9]^3 ones the authors published for Figure 7b (Qp = 1, R = 1 for U = 1 and
Qp = 5, R = 0.8 for U = 3; the paper's text says seven), all with H = 5 and antipodal swaps.

For each configuration a *ladder* raises N = 1, 2, ...:

* **resolved(N)**: in a strict majority of the seeds whose N drones the generator could
  place, the engine outcome is ``reached`` -- every drone at its goal within the
  scenario's *simulated* time limit (never a wall-clock timeout);
* the ladder stops after ``patience`` consecutive unresolved N (full mode 2, quick 1),
  when no seed can place N drones (the generator's limit, not the controller's), or at
  the cap N_max (full mode: floor(N_dyn_jam) + 2 with the tables' convention; ``--n-max K``
  overrides it, ``--n-max packing`` sets it to each configuration's finite packing number;
  quick mode min(3, floor(N_dyn_jam) + 1)); ``--only TEXT`` keeps the configurations whose
  label contains TEXT;
* **resolved count** = the largest resolved N visited (0 when not even N = 1 resolves);
  the largest N with every N' <= N resolved is reported beside it.

``--controllers mpc,coordinated`` climbs a ladder per configuration and controller (the MPC alone
and under the coordination layer, :mod:`.controllers`), reported side by side. The ladder itself
(:class:`Ladder`, :class:`LadderPlan`, :func:`run_ladders`, :func:`ladder_table`) also serves
``experiment capacity`` (:mod:`.capacity`), which climbs to the packing number and counts an N as
resolved only when every seed reaches.

Report folder: ``runs.csv`` (one row per run), ``summary.md`` (ladders), ``findings.md``,
``fig7_validation.png``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..core import bounds as B
from ..core.domain import cube
from ..core.packing import best_packing
from ..core.config_checks import ConfigError
from . import paper
from .aggregate import group_by, reached, simulated
from .controllers import DEFAULT_CONTROLLERS, with_controller
from .report import OUTCOME_LABELS, fmt, load_runs, md_table, median, outcome_sentence, pct, write_csv, write_text
from .session import ExperimentOptions, open_session
from .spec import RunSpec, scenario_spec
from .twins import LayerTwins
from .worker import ERROR, NOT_PLACEABLE, OUTCOMES_ALL, RESULT_FIELDS

__all__ = ['NAME', 'DESCRIPTION', 'Config', 'CONFIGS', 'QUICK_CONFIGS', 'Ladder', 'LadderPlan', 'RULES',
           'level_verdict', 'finite_packing', 'run_ladders', 'run_and_report', 'write_ladder_report', 'ladder_cap',
           'ladder_table', 'controller_comparison', 'figure_panel', 'domain_figure',
           'COLUMNS', 'run']

NAME = 'validation'
DESCRIPTION = 'Figure 7: drones resolved by the controller vs the analytic jamming numbers'


@dataclass(frozen=True)
class Config:
    """One validation configuration.

    Attributes
    ----------
    domain : str
        ``cube8`` ([0,8]^3), ``cube9`` ([0,9]^3) or ``cube5`` ([0,5]^3, the example of Section 5.3.1).
    radius : float
        Safety radius r_s [m].
    u_max, v_max : float
        Acceleration [m/s^2] and speed [m/s] limits.
    q_position, r_input : float
        MPC weights Qp and R.
    """

    domain: str
    radius: float
    u_max: float
    v_max: float
    q_position: float
    r_input: float

    @property
    def side(self) -> float:
        """Cube side L [m]."""
        return {'cube5': 5.0, 'cube8': 8.0, 'cube9': 9.0}[self.domain]

    @property
    def domain_label(self) -> str:
        """``[0,L]^3``."""
        return f'[0,{self.side:g}]^3'

    @property
    def label(self) -> str:
        """Short name, e.g. ``[0,9]^3 r2 U1 V2.5`` (the radius only for [0,9]^3, as in Figure 7)."""
        r = f' r{self.radius:g}' if self.domain == 'cube9' else ''
        return f'{self.domain_label}{r} U{self.u_max:g} V{self.v_max:g}'

    @property
    def volume(self) -> float:
        """|Omega| [m^3]."""
        return self.side ** 3

    @property
    def n_dyn_jam_tables(self) -> float:
        """delta3 |Omega| / V(B_rho_dyn_jam) (Tables 1-2)."""
        return B.dynamic_jamming_number_tables(self.volume, self.radius, self.v_max, self.u_max)

    @property
    def n_dyn_jam_definition2(self) -> float:
        """theta3 |Omega| / V(B_rho_dyn) (Definition 2)."""
        return B.dynamic_jamming_number_definition2(self.volume, self.radius, self.v_max, self.u_max)

    @property
    def paper_counts(self) -> tuple:
        """The authors' (expected, resolved) of Figure 7; (None, None) for a configuration not in it."""
        return paper.FIGURE7.get((self.domain, self.radius, self.u_max, self.v_max), (None, None))


def _weights(u: float) -> tuple[float, float]:
    return (1.0, 1.0) if u == 1.0 else (5.0, 0.8)


CONFIGS = tuple(
    Config(d, r, u, v, *((6.0, 1.0) if d == 'cube8' else _weights(u))) for (d, r, u, v) in paper.FIGURE7)
"""All eleven configurations, in the order of :data:`.paper.FIGURE7`."""

QUICK_CONFIGS = (Config('cube9', 2.0, 3.0, 5.0, 5.0, 0.8), Config('cube8', 1.0, 1.0, 5.0, 6.0, 1.0))
"""The two configurations of ``--quick``: small, fast, and the paper's sanity check (U1, V5)."""

PARAM_COLUMNS = ('key', 'config', 'controller', 'domain', 'radius_m', 'u_max_mps2', 'v_max_mps', 'q_position', 'r_input',
                 'horizon', 'n_drones', 'seed', 'time_limit_s', 'n_cap', 'patience', 'rule', 'n_dyn_jam_tables',
                 'n_dyn_jam_definition2', 'packing_finite', 'paper_expected', 'paper_resolved')
COLUMNS = PARAM_COLUMNS + tuple(c for c in RESULT_FIELDS if c not in PARAM_COLUMNS)
"""Columns of ``runs.csv``."""


@functools.cache
def finite_packing(side: float, radius: float) -> int:
    """The most balls of radius ``radius`` [m] our search fits in the cube [0, side]^3 (:func:`..core.packing.best_packing`)."""
    return best_packing(cube(side), radius).count


RULES = ('majority', 'all')
"""When an N counts as resolved: ``majority`` (validation, as the paper: reached in a strict majority of the
placeable seeds) or ``all`` (capacity: reached in every placeable seed)."""


@dataclass
class Ladder:
    """The N-ladder of one configuration and controller (see the module docstring for the rule).

    Attributes
    ----------
    config : Config
        The configuration.
    seeds : tuple of int
        Seeds run at every N.
    n_cap : int
        Largest N tried.
    patience : int
        Consecutive unresolved N after which the ladder stops.
    controller : str
        :data:`.controllers.CONTROLLERS` name.
    rule : str
        :data:`RULES`.
    n_start : int
        First N of the ladder.
    """

    config: Config
    seeds: tuple
    n_cap: int
    patience: int
    controller: str = 'mpc'
    rule: str = 'majority'
    n_start: int = 1

    def __post_init__(self):
        self.outcomes: dict[int, dict[int, str]] = {}
        self.misses = 0
        self.stop_reason: str | None = None

    def record(self, n: int, seed: int, outcome: str) -> bool:
        """Store one run's outcome; True when level ``n`` is complete and has been decided."""
        level = self.outcomes.setdefault(n, {})
        level[seed] = outcome
        if len(level) < len(self.seeds):
            return False
        self.decide(n)
        return True

    def decide(self, n: int) -> None:
        """Apply the stopping rule after level ``n``."""
        verdict = level_verdict(list(self.outcomes[n].values()), self.rule)
        if verdict == 'not placeable':
            self.stop_reason = f'generator cannot place N = {n}'
        elif verdict == 'resolved':
            self.misses = 0
            if n >= self.n_cap:
                self.stop_reason = f'cap N_max = {self.n_cap} reached'
        else:
            self.misses += 1
            if self.misses >= self.patience:
                self.stop_reason = f'{self.patience} consecutive unresolved N'
            elif n >= self.n_cap:
                self.stop_reason = f'cap N_max = {self.n_cap} reached'


def level_verdict(outcomes: list[str], rule: str = 'majority') -> str:
    """``resolved``, ``unresolved`` or ``not placeable`` for the outcomes of one N (all seeds).

    Resolved: ``reached`` in a strict majority of the placeable seeds (``rule='majority'``) or in every
    placeable seed (``rule='all'``).
    """
    if rule not in RULES:
        raise ValueError(f'rule: must be one of {RULES}, got {rule!r}')
    placed = [o for o in outcomes if o != NOT_PLACEABLE]
    if not placed:
        return 'not placeable'
    ok = sum(o == 'reached' for o in placed)
    return 'resolved' if (2 * ok > len(placed) if rule == 'majority' else ok == len(placed)) else 'unresolved'


def ladder_cap(cfg: Config, quick: bool, n_max: int | str | None) -> int:
    """The largest N of a validation ladder (module docstring): ``--n-max`` (an integer or ``packing``), else
    floor(N_dyn_jam) + 2 (quick: min(3, floor(N_dyn_jam) + 1)).
    """
    if n_max == 'packing':
        return finite_packing(cfg.side, cfg.radius)
    if n_max is not None:
        return int(n_max)
    if quick:
        return min(3, int(math.floor(cfg.n_dyn_jam_tables)) + 1)
    return int(math.floor(cfg.n_dyn_jam_tables)) + 2


def select_configs(configs, only: str | None):
    """The configurations whose label contains ``only`` (all when None); ConfigError on ``--only`` when none does."""
    if only is None:
        return configs
    chosen = tuple(c for c in configs if only in c.label)
    if not chosen:
        raise ConfigError('--only', f'no configuration label contains {only!r}; labels: '
                          + ', '.join(c.label for c in configs))
    return chosen


@dataclass(frozen=True)
class LadderPlan:
    """What a ladder experiment climbs: configurations x controllers, each from ``n_start`` to its cap.

    Attributes
    ----------
    configs : tuple of Config
        The configurations.
    controllers : tuple of str
        :data:`.controllers.CONTROLLERS` names; one ladder per configuration and controller.
    seeds : tuple of int
        Seeds run at every N.
    patience : int
        Consecutive unresolved N after which a ladder stops.
    time_limit_s : float
        Simulated-time limit of every run [s].
    rule : str
        :data:`RULES`.
    n_start : int
        First N of every ladder.
    n_caps : dict
        Config label -> largest N tried.
    horizon : int
        MPC horizon H [steps].
    """

    configs: tuple
    controllers: tuple
    seeds: tuple
    patience: int
    time_limit_s: float
    rule: str = 'majority'
    n_start: int = 1
    n_caps: dict = field(default_factory=dict)
    horizon: int = 5

    def ladders(self) -> list:
        """One fresh :class:`Ladder` per configuration and controller, in plan order."""
        return [Ladder(c, self.seeds, self.n_caps[c.label], self.patience, ctl, self.rule, self.n_start)
                for c in self.configs for ctl in self.controllers]


def _spec(lad: Ladder, n: int, seed: int, plan: LadderPlan) -> RunSpec:
    cfg = lad.config
    slug = cfg.label.replace('[0,', 'cube').replace(']^3', '').replace(' ', '_')
    sc = scenario_spec(f'val_{slug}_n{n}_s{seed}', {'type': 'cube', 'side': cfg.side}, n, cfg.radius, cfg.v_max, cfg.u_max,
                       seed, horizon=plan.horizon, time_limit_s=plan.time_limit_s, q_position=cfg.q_position,
                       r_input=cfg.r_input)
    exp, res = cfg.paper_counts
    params = {'config': cfg.label, 'controller': lad.controller, 'domain': cfg.domain_label, 'radius_m': cfg.radius,
              'u_max_mps2': cfg.u_max, 'v_max_mps': cfg.v_max, 'q_position': cfg.q_position, 'r_input': cfg.r_input,
              'horizon': plan.horizon, 'n_drones': n, 'seed': seed, 'time_limit_s': plan.time_limit_s,
              'n_cap': lad.n_cap, 'patience': lad.patience, 'rule': lad.rule,
              'n_dyn_jam_tables': cfg.n_dyn_jam_tables, 'n_dyn_jam_definition2': cfg.n_dyn_jam_definition2,
              'packing_finite': finite_packing(cfg.side, cfg.radius), 'paper_expected': exp, 'paper_resolved': res}
    return RunSpec('simulate', with_controller(sc, lad.controller), seed, params)


def run_ladders(options: ExperimentOptions, plan: LadderPlan, columns=None) -> list:
    """Climb every ladder of ``plan`` (each N once the previous one is decided, every ladder in parallel),
    write ``runs.csv`` (``columns``, default :data:`COLUMNS`) to ``options.out``; returns the ladders. Where the MPC
    alone and the layer climb the same configuration, an MPC run whose layer twin took no plan is not flown again
    (:mod:`.twins`).
    """
    ladders = plan.ladders()
    out = Path(options.out)
    index: dict[str, list] = {}
    visited: list[tuple[RunSpec, dict]] = []
    upper = sum((lad.n_cap - lad.n_start + 1) * len(plan.seeds) for lad in ladders)
    budget = options.limit
    with open_session(options, upper=min(upper, budget) if budget else upper) as session:
        runner = session.runner
        twins = LayerTwins(ladders, runner)

        def start(lad: Ladder, n: int) -> None:
            for seed in plan.seeds:
                spec = _spec(lad, n, seed, plan)
                index.setdefault(spec.key, []).append((lad, n, seed))
                twins.start(lad, n, seed, spec)

        started = 0
        for lad in ladders:
            if budget is None or started < budget:
                start(lad, lad.n_start)
                started += len(plan.seeds)
        while runner.pending or twins.release(everything=True):
            spec, res = runner.next_done()
            visited.append((spec, res))
            twins.finished(spec, res)
            lad, n, seed = index[spec.key].pop(0)
            if lad.record(n, seed, res.get('outcome', ERROR)) and lad.stop_reason is None:
                if budget is None or started < budget:
                    start(lad, n + 1)
                    started += len(plan.seeds)
                else:
                    lad.stop_reason = '--limit reached'
            twins.release()
        session.notes.update(ladders={f'{lad.config.label} {lad.controller}': lad.stop_reason for lad in ladders})
    if options.cached_only:             # a level with seeds not cached is no verdict: it is left out
        by = {(lad.config.label, lad.controller): lad for lad in ladders}
        visited = [(spec, res) for spec, res in visited
                   if len(by[(spec.params['config'], spec.params['controller'])].outcomes[spec.params['n_drones']])
                   == len(plan.seeds)]
    order = {c.label: i for i, c in enumerate(plan.configs)}
    ctl_order = {c: i for i, c in enumerate(plan.controllers)}
    visited.sort(key=lambda sr: (order[sr[0].params['config']], ctl_order[sr[0].params['controller']],
                                 sr[0].params['n_drones'], sr[0].params['seed']))
    rows = [{'key': spec.key, **spec.params, **res} for spec, res in visited]
    write_csv(out / 'runs.csv', rows, columns or COLUMNS)
    return ladders


def run(options: ExperimentOptions) -> Path:
    """Run (or resume) every ladder and write the report folder; returns it."""
    configs = select_configs(QUICK_CONFIGS if options.quick else CONFIGS, options.extra.get('only'))
    n_max = options.extra.get('n_max')
    plan = LadderPlan(configs, tuple(options.extra.get('controllers', DEFAULT_CONTROLLERS)),
                      tuple(range(options.seeds or (1 if options.quick else 3))), 1 if options.quick else 2,
                      20.0 if options.quick else 60.0, n_caps={c.label: ladder_cap(c, options.quick, n_max) for c in configs})
    return run_and_report(options, plan, write_report)


def run_and_report(options: ExperimentOptions, plan: LadderPlan, write_report, columns=None) -> Path:
    """Climb the ladders of ``plan`` (:func:`run_ladders`), then ``write_report(out, configs)``; returns the folder."""
    run_ladders(options, plan, columns)
    write_report(Path(options.out), plan.configs)
    return Path(options.out)


def write_ladder_report(out: Path, configs, summary_markdown, findings_markdown, figure, figure_name: str) -> None:
    """``summary.md``, ``findings.md`` and the figure ``figure_name`` of a ladder experiment from ``out/runs.csv``:
    ``summary_markdown(rows, table)``, ``findings_markdown(rows, table)``, ``figure(table, path)`` with the table of
    :func:`ladder_table`.
    """
    rows = load_runs(out / 'runs.csv')
    table = ladder_table(rows, configs)
    write_text(out / 'summary.md', summary_markdown(rows, table))
    write_text(out / 'findings.md', findings_markdown(rows, table))
    figure(table, out / figure_name)


def write_report(out: Path, configs) -> None:
    """``summary.md``, ``findings.md`` and ``fig7_validation.png`` from ``out/runs.csv``."""
    write_ladder_report(out, configs, summary_markdown, findings_markdown, figure, 'fig7_validation.png')


def ladder_table(rows: list[dict], configs) -> list[dict]:
    """Per configuration and controller (in ``configs`` order, those with runs): the ladder as recomputed from the rows.

    Keys: ``config``, ``controller``, ``levels`` (N -> (reached, placeable, verdict)), ``resolved``,
    ``contiguous`` (the largest N with every N' from the ladder's first N up to it resolved),
    ``first_unresolved``, ``stop``, ``capped``, ``climbing`` (the runs stopped before the ladder did: --limit, an
    interrupt, --cached-only), ``rule``, jamming numbers and the paper's counts.
    """
    out = []
    groups = group_by(rows, 'config', 'controller')
    controllers = list(dict.fromkeys(r['controller'] for r in rows))
    for cfg in configs:
        for ctl in controllers:
            sel = groups.get((cfg.label, ctl))
            if sel:
                out.append(_ladder_row(cfg, ctl, sel))
    return out


def _ladder_row(cfg: Config, controller: str, sel: list[dict]) -> dict:
    rule = sel[0].get('rule') or 'majority'
    levels = {}
    for (n,), cell in sorted(group_by(sel, 'n_drones').items()):
        outcomes = [r['outcome'] for r in cell]
        placed = [o for o in outcomes if o != NOT_PLACEABLE]
        levels[n] = (sum(o == 'reached' for o in placed), len(placed), level_verdict(outcomes, rule))
    resolved = max((n for n, lv in levels.items() if lv[2] == 'resolved'), default=0)
    first = min(levels)
    contiguous = first - 1
    for n in sorted(levels):
        if n != contiguous + 1 or levels[n][2] != 'resolved':
            break
        contiguous = n
    first_un = min((n for n, lv in levels.items() if lv[2] == 'unresolved'), default=None)
    n_cap, patience = sel[0]['n_cap'], sel[0]['patience']
    last = max(levels)
    misses = 0
    for n in sorted(levels):
        misses = 0 if levels[n][2] == 'resolved' else misses + 1
    if levels[last][2] == 'not placeable':
        stop = f'generator cannot place N = {last}'
    elif misses >= patience:
        stop = f'{patience} consecutive unresolved N'
    elif last >= n_cap:
        stop = f'cap N_max = {n_cap}'
    else:
        stop = None
    climbing = stop is None
    stop = stop or 'incomplete (--limit or --cached-only)'
    exp, res = cfg.paper_counts
    return {'config': cfg.label, 'controller': controller, 'rule': rule, 'domain': cfg.domain,
            'domain_label': cfg.domain_label, 'radius': cfg.radius, 'levels': levels, 'resolved': resolved,
            'contiguous': contiguous, 'first_unresolved': first_un, 'stop': stop, 'climbing': climbing,
            'capped': levels[last][2] == 'resolved' and last >= n_cap, 'n_cap': n_cap,
            'n_dyn_jam_tables': sel[0]['n_dyn_jam_tables'], 'n_dyn_jam_definition2': sel[0]['n_dyn_jam_definition2'],
            'packing_finite': sel[0]['packing_finite'], 'paper_expected': exp, 'paper_resolved': res,
            'weights': (sel[0]['q_position'], sel[0]['r_input'])}


def _levels_text(levels: dict) -> str:
    return ', '.join(f'{n}:{ok}/{placed}' if placed else f'{n}:n.p.' for n, (ok, placed, _) in levels.items())


def summary_markdown(rows: list[dict], table: list[dict]) -> str:
    """``summary.md``: rule, outcome counts, one row per configuration with its ladder."""
    seeds = sorted({r['seed'] for r in rows})
    patience = rows[0]['patience'] if rows else '?'
    out = ['# Validation (Figure 7, Section 5.3.2)', '',
           f'- H = 5, dt = 0.1 s, antipodal swaps, seeds {seeds}, simulated time limit '
           f'{rows[0]["time_limit_s"] if rows else "?"} s; MPC fast, no terminal condition.',
           '- resolved(N): reached (all drones at their goals within the simulated time limit) in a strict majority of '
           f'the placeable seeds. Ladder N = 1, 2, ... stops after {patience} consecutive unresolved N, when the generator '
           'cannot place N drones, or at the cap N_max.',
           f'- {outcome_sentence(rows)}', '']
    body = []
    for t in table:
        body.append([t['config'], t['controller'], f'{t["weights"][0]:g}/{t["weights"][1]:g}', fmt(t['n_dyn_jam_tables'], 2),
                     fmt(t['n_dyn_jam_definition2'], 3), str(t['packing_finite']), str(t['paper_expected']),
                     str(t['paper_resolved']), str(t['resolved']) + (' (cap)' if t['capped'] else ''), str(t['contiguous']),
                     t['stop'], _levels_text(t['levels'])])
    out += [md_table(['configuration', 'controller', 'Qp/R', 'N_dyn_jam (delta3)', 'Def. 2 (theta3)', 'finite packing',
                      'paper expected', 'paper resolved', 'ours resolved', 'ours 1..N all', 'ladder stopped',
                      'N: reached/placeable'], body), '']
    out += ['## Runs by outcome and configuration', '']
    body = []
    for (cfg, ctl), cell in group_by(rows, 'config', 'controller').items():
        c = {o: sum(r['outcome'] == o for r in cell) for o in OUTCOMES_ALL}
        body.append([f'{cfg} ({ctl})', str(len(cell))] + [str(v) for v in c.values()]
                    + [fmt(median(simulated(cell), 'step_ms_median'), 1), fmt(sum(r['wall_time_s'] or 0 for r in cell), 0)])
    out += [md_table(['configuration', 'runs'] + [OUTCOME_LABELS[o] for o in OUTCOMES_ALL]
                     + ['step ms (median)', 'summed wall [s]'], body)]
    return '\n'.join(out)


def findings_markdown(rows: list[dict], table: list[dict]) -> str:
    """``findings.md``: our resolved counts beside the paper's and the analytic numbers, from the runs."""
    several = len({t['controller'] for t in table}) > 1
    out = ['# Findings: validation', '', f'- Outcomes: {outcome_sentence(rows)}.',
           '- Definition: resolved(N) = engine outcome "reached" (every drone at its goal within the simulated time '
           'limit, never a wall-clock timeout) in a strict majority of the placeable seeds; resolved count = the largest '
           'resolved N of the ladder.',
           '- Resolved per configuration: ' + '; '.join(
               f'{_name(t, several)}: ours {t["resolved"]}{"+" if t["capped"] else ""}, paper {t["paper_resolved"]}'
               for t in table) + ' ("+": the ladder hit its cap N_max).']
    if several:
        out.append(controller_comparison(table))
    eq = [t for t in table if t['resolved'] == t['paper_resolved']]
    hi = [t for t in table if t['resolved'] > t['paper_resolved']]
    lo = [t for t in table if t['resolved'] < t['paper_resolved']]
    out.append(f'- Agreement with the paper\'s resolved counts: equal in {len(eq)} of {len(table)}, ours higher in {len(hi)}'
               f'{" (" + ", ".join(t["config"] for t in hi) + ")" if hi else ""}, ours lower in {len(lo)}'
               f'{" (" + ", ".join(t["config"] for t in lo) + ")" if lo else ""}.')
    above = [t for t in table if t['resolved'] > math.floor(t['n_dyn_jam_tables'])]
    out.append(f'- Above the tables\' dynamic jamming number (delta3 |Omega| / V(B_rho_dyn_jam), which the paper treats as '
               f'the limit the controller "never exceeds"): ours resolved more than floor(N_dyn_jam) drones in {len(above)} '
               f'of {len(table)} configurations' + (': ' + ', '.join(
                   f'{t["config"]} ({t["resolved"]} > {fmt(t["n_dyn_jam_tables"], 2)})' for t in above) if above else '')
               + '.')
    above2 = [t for t in table if t['resolved'] > t['n_dyn_jam_definition2']]
    out.append(f'- Above Definition 2\'s number (theta3 |Omega| / V(B_rho_dyn)): in {len(above2)} of {len(table)} '
               'configurations' + (': ' + ', '.join(
                   f'{t["config"]} ({t["resolved"]} > {fmt(t["n_dyn_jam_definition2"], 3)})' for t in above2) if above2 else '')
               + '.')
    below = [t for t in table if t['resolved'] < math.floor(t['n_dyn_jam_tables'])]
    out.append(f'- Below floor(N_dyn_jam) (the controller does not reach the analytic number): {len(below)} of {len(table)}'
               + (': ' + ', '.join(f'{t["config"]} ({t["resolved"]} < {math.floor(t["n_dyn_jam_tables"])})' for t in below)
                  if below else '') + '.')
    sanity = [r for r in rows if r['config'] == '[0,8]^3 U1 V5' and r['n_drones'] == 1]
    if sanity:
        ok = reached(sanity)
        out.append(f'- [0,8]^3 U1 V5, which the paper calls "analytically infeasible even for a single drone" (paper '
                   f'resolved 0): our N = 1 runs reached the goal in {pct(len(ok), len(sanity))} of the seeds'
                   + (f', median time to goal {fmt(median(ok, "time_to_goal_s"), 1)} s simulated' if ok else '')
                   + f'; outcomes {sorted({r["outcome"] for r in sanity})}.')
    capped = [t for t in table if t['capped']]
    if capped:
        out.append('- Ladders that hit their cap (the true resolved count may be higher): '
                   + ', '.join(f'{t["config"]} (N_max = {t["n_cap"]})' for t in capped) + '.')
    cube9 = [t for t in table if t['domain'] == 'cube9']
    out.append(f'- [0,9]^3: the paper\'s text and the Figure 7 caption speak of {paper.FIGURE7_TEXT_CUBE9_COUNT} '
               f'configurations; the authors\' published results list six, which are the ones defined here '
               f'({len(cube9)} of them in this invocation).')
    fin = {(t['domain_label'], t['radius']): t['packing_finite'] for t in table}
    out.append('- Finite-domain packing lower bound (balls inside the domain, core.packing): '
               + ', '.join(f'{d} r = {r:g} m: {v}' for (d, r), v in sorted(fin.items())) + '.')
    return '\n'.join(out)


def _name(t: dict, several: bool) -> str:
    return f'{t["config"]} ({t["controller"]})' if several else t['config']


def controller_comparison(table: list[dict]) -> str:
    """One findings line: per configuration, the resolved count under the coordination layer against the MPC
    alone (the layer only changes where drones try to go, so it should never resolve fewer).
    """
    by = {(t['config'], t['controller']): t for t in table}
    pairs = [(by[(c, 'mpc')], by[(c, 'coordinated')]) for c in dict.fromkeys(t['config'] for t in table)
             if (c, 'mpc') in by and (c, 'coordinated') in by]
    more = [(a, b) for a, b in pairs if b['resolved'] > a['resolved']]
    fewer = [(a, b) for a, b in pairs if b['resolved'] < a['resolved']]
    def names(sel):
        return ' (' + ', '.join(f'{a["config"]}: {a["resolved"]} -> {b["resolved"]}' for a, b in sel) + ')' if sel else ''
    return (f'- Coordination layer against the MPC alone: resolved more drones in {len(more)} of {len(pairs)} '
            f'configurations{names(more)}, as many in {len(pairs) - len(more) - len(fewer)}, fewer in '
            f'{len(fewer)}{names(fewer)}.')


def figure(table: list[dict], path: Path) -> None:
    """Figure 7 layout: one panel per domain with the analytic numbers, the paper's counts and ours."""
    domain_figure(table, path, (('cube8', '(a) [0,8]^3, r_s = 1 m'), ('cube9', '(b) [0,9]^3, r_s in {1, 1.5, 2} m')),
                  {'paper expected': 'paper_expected', 'paper resolved': 'paper_resolved'})


def domain_figure(table: list[dict], path: Path, domains, extra: dict, **plot_options) -> None:
    """A ladder experiment's figure: one :func:`figure_panel` (with the ``extra`` bars) per (domain, title) of
    ``domains`` that has rows, drawn by :func:`.figures.plot_validation` (``plot_options``, e.g. ``title``); none
    without rows (e.g. ``--cached-only`` before the first run finished).
    """
    from .figures import plot_validation

    panels = [figure_panel(title, sel, extra) for dom, title in domains
              for sel in [[t for t in table if t['domain'] == dom]] if sel]
    if panels:
        plot_validation(panels, path, **plot_options)


def figure_panel(title: str, table: list[dict], extra: dict) -> dict:
    """One panel of :func:`.figures.plot_validation` from ladder rows of one domain: the analytic numbers, the
    ``extra`` bars (name -> ladder-row key) and ours per controller ("ours resolved" with one controller).
    """
    configs = list(dict.fromkeys(t['config'] for t in table))
    controllers = list(dict.fromkeys(t['controller'] for t in table))
    by = {(t['config'], t['controller']): t for t in table}
    first = [next(t for t in table if t['config'] == c) for c in configs]
    bars = {'N_dyn_jam delta3 (tables)': [t['n_dyn_jam_tables'] for t in first],
            'N_jam theta3 rho_dyn (Def. 2)': [t['n_dyn_jam_definition2'] for t in first],
            **{name: [float('nan') if t[key] is None else t[key] for t in first] for name, key in extra.items()}}
    capped = {}
    for ctl in controllers:
        name = 'ours resolved' if len(controllers) == 1 else f'ours resolved, {ctl}'
        bars[name] = [by[(c, ctl)]['resolved'] if (c, ctl) in by else float('nan') for c in configs]
        capped[name] = [(c, ctl) in by and by[(c, ctl)]['capped'] for c in configs]
    return {'title': title, 'labels': [c.split(' ', 1)[1] for c in configs], 'bars': bars,
            'capped': [any(col) for col in zip(*capped.values())] if capped else [], 'capped_bars': capped}
