"""What a joint-MPC solve returns, and the two safety margins every back-end adds to its constraints.

:class:`QPSolution` is the outcome of one solve of any back-end: the structured QP
(:mod:`.structured`), its Clarabel reference (:mod:`.clarabel_reference`) and the exact NLP
(:mod:`..backends.exact_nlp`). The margins keep a solver's tolerance on the safe side of the true
constraints:

* separation [m]: ``n . (p_k(h) - p_l(h)) >= r_k + r_l + SEP_MARGIN_M`` (the QPs' linearised
  half-spaces) and ``||p_k(h) - p_l(h)|| >= r_k + r_l + SEP_MARGIN_M`` (the NLP);
* airspace [m]: the safety ball of radius r_k stays ``DOMAIN_MARGIN_M`` inside, i.e.
  ``lo + r_k + DOMAIN_MARGIN_M <= p_k(h) <= hi - r_k - DOMAIN_MARGIN_M`` in a box and
  ``||p_k(h) - c|| <= R - r_k - DOMAIN_MARGIN_M`` in a sphere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ['QPSolution', 'SEP_MARGIN_M', 'DOMAIN_MARGIN_M']

SEP_MARGIN_M = 1e-5
"""Added to r_k + r_l in the QP [m], so the solver's tolerance never eats into the true constraint."""

DOMAIN_MARGIN_M = 1e-6
"""Added to r_k at the airspace boundary [m], for the same reason."""


@dataclass
class QPSolution:
    """Outcome of one convexified solve.

    Attributes
    ----------
    inputs : array (N, H, 3) or None
        The optimal inputs [m/s^2], None when the solver found no solution.
    status : str
        The solver's status (``Solved``, ``AlmostSolved``, ``PrimalInfeasible``, ...).
    iterations : int
        Interior-point iterations.
    solve_time_s : float
        Assembly and solve time [s].
    active_separation : list of (k, l, h)
        Separation rows with slack below 1e-6 m.
    """

    inputs: np.ndarray | None
    status: str
    iterations: int
    solve_time_s: float
    active_separation: list
