"""Whole-body controller: named tasks -> stacked least-squares objective -> QP -> torques.

* :mod:`.gains`: task gains and weights;
* :mod:`.tasks`: the tasks (COM, orientation, foot, posture), each an error and a Jacobian, and the
  stack that turns them into the QP's objective rows;
* :mod:`.qp`: the full task-space inverse-dynamics QP (problem build); :mod:`.reduced`: its
  single-support form with the equality constraints eliminated; :mod:`.solver`: the OSQP problem;
* :mod:`.controller`: one control tick from task references to actuator torques.
"""

from controllers.wbc.controller import Reference, WholeBodyController
from controllers.wbc.gains import WbcGains
from controllers.wbc.qp import Contact, QpBuilder, QpProblem
from controllers.wbc.reduced import ReducedQpBuilder
from controllers.wbc.solver import WholeBodyQP
from controllers.wbc.tasks import Objective, Task

__all__ = [
    "Contact",
    "Objective",
    "QpBuilder",
    "QpProblem",
    "ReducedQpBuilder",
    "Reference",
    "Task",
    "WbcGains",
    "WholeBodyController",
    "WholeBodyQP",
]
