"""The convexified joint-MPC QP (Section 3.2, linearised separation): its solvers and their shared types.

* :class:`StructuredQP` (:mod:`.structured`): the controller's solver, a structure-exploiting
  interior point with a warm active-set path; built from :mod:`.assembly`, :mod:`.cones`,
  :mod:`.linalg`, :mod:`.interior_point` and :mod:`.active_set`.
* :class:`ClarabelQP` (:mod:`.clarabel_reference`): the same problem in sparse form, solved by
  Clarabel; the reference the tests and ``scripts/bench_qp.py`` check the structured one against.
* :class:`QPSolution`, :data:`SEP_MARGIN_M`, :data:`DOMAIN_MARGIN_M` (:mod:`.solution`): what
  every back-end returns and the margins [m] it adds to the separation and airspace constraints.

Both solvers are built from one :class:`~..problem.MPCProblem`.
"""

from .clarabel_reference import ClarabelQP
from .solution import DOMAIN_MARGIN_M, SEP_MARGIN_M, QPSolution
from .structured import StructuredQP

__all__ = ['StructuredQP', 'ClarabelQP', 'QPSolution', 'SEP_MARGIN_M', 'DOMAIN_MARGIN_M']
