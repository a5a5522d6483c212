"""The whole-body controller's tasks, each an error and a Jacobian (see :mod:`.task`)."""

from controllers.wbc.tasks.com import ComTask
from controllers.wbc.tasks.foot import FootTask
from controllers.wbc.tasks.orientation import OrientationTask
from controllers.wbc.tasks.posture import PostureTask
from controllers.wbc.tasks.task import Objective, Task, TaskStack

__all__ = [
    "ComTask",
    "FootTask",
    "Objective",
    "OrientationTask",
    "PostureTask",
    "Task",
    "TaskStack",
]
