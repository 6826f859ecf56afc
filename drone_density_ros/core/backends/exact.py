"""The ``exact`` back-end: the nonconvex joint problem of Section 3.2, solved by CasADi + IPOPT.

One NLP solve per tick (:class:`.exact_nlp.ExactNLP`) from the warm start, with the true
separation constraints of the kept pairs; its solution is the only candidate (solved
exactly when IPOPT reports ``Solve_Succeeded``). The NLP breaks the symmetry of head-on
swaps in its cost, scaled so that ``symmetry_break = 0`` turns it off as it does for ``fast``.
"""

from __future__ import annotations

import numpy as np

from . import Proposal

__all__ = ['ExactBackend']

SYMMETRY_BIAS_PER_RAD = 5.0
"""The NLP's tie-break weight per unit of ``symmetry_break`` (0.1 -> 0.5, the NLP's default)."""


class ExactBackend:
    """The exact NLP as a back-end (see the module docstring)."""

    def __init__(self, problem, settings, pairs):
        from .exact_nlp import ExactNLP

        self.problem, self.pairs = problem, pairs
        self.nlp = ExactNLP(problem, symmetry_bias=SYMMETRY_BIAS_PER_RAD * settings.symmetry_break, seed=settings.seed)

    def reset(self) -> None:
        """Forget the NLP's warm start."""
        reset = getattr(self.nlp, 'reset', None)
        if reset is not None:
            reset()

    def propose(self, tick, guess: np.ndarray) -> Proposal:
        """One NLP solve from ``guess``."""
        sol = self.nlp.solve(tick.states, tick.goals, guess, self.pairs.index, tick.kept, need=tick.planning_need,
                             input_reference=tick.input_reference)
        cands = [(sol.inputs, sol.status == 'Solve_Succeeded')] if sol.inputs is not None else []
        return Proposal(cands, sol.status, sol.iterations, 1)
