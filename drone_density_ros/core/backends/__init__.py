"""MPC back-ends: what proposes the nominal plans of a tick (the safety filter decides what is applied).

Contract. A back-end is built by a factory ``factory(problem, settings, pairs)`` --
:class:`~..problem.MPCProblem`, :class:`~..scenario.MPCSettings`,
:class:`~..pairs.PairGeometry` -- registered in :data:`..registry.BACKENDS` (or named in a
scenario as ``package.module:attribute``), and has

* ``propose(tick, guess) -> Proposal``: candidate input plans (N, H, 3) [m/s^2; world],
  newest first, for the tick's states and goals (:class:`~..controller.Tick`), starting from
  ``guess`` (the previous plan shifted by one step); may stop early once
  ``tick.past_deadline()``;
* ``reset()``: forget warm starts.

It need not be safe: :class:`~..mpc.JointMPC` applies a candidate only after
:func:`~..safety.check_plan` passes on its exact roll-out and the safety filter certifies
it, and falls back otherwise. Built-ins: ``fast`` (:mod:`.sqp`, the convexified problem,
structured QP) and ``exact`` (:mod:`.exact`, the nonconvex problem, CasADi + IPOPT).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ['Backend', 'Proposal']


@dataclass
class Proposal:
    """What a back-end proposes for one tick.

    Attributes
    ----------
    candidates : list of (inputs, exact)
        Input plans (N, H, 3) [m/s^2], newest first, each with whether the solver solved it
        to full accuracy (``solved`` rather than ``solved_inexact`` when it is applied).
    status : str
        The solver's own status text of the last solve.
    iterations : int
        Solver iterations over all solves of the tick.
    solves : int
        Solves in the tick (re-linearisations of the SQP, NLP calls).
    """

    candidates: list = field(default_factory=list)
    status: str = 'not_run'
    iterations: int = 0
    solves: int = 0


@runtime_checkable
class Backend(Protocol):
    """See the module docstring."""

    def propose(self, tick, guess: np.ndarray) -> Proposal:
        """Candidate plans for ``tick`` from the warm start ``guess`` (N, H, 3)."""

    def reset(self) -> None:
        """Forget warm starts."""
