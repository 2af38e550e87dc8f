"""optik: constrained inverse kinematics of robot manipulators, posed as optimization.

One kinematic model, written once in CasADi, evaluated by every solver through compiled
functions.

Published as ``optik-ik`` (``pip install optik-ik``), imported as ``optik``; importing it
warns when another package that also installs ``optik`` (``optik-py``) is installed beside it
(:mod:`optik._clash`).

Example:
    >>> import optik
    >>> robot = optik.robots.load("ur5")
    >>> T = robot.fk(robot.q("ready"))
    >>> J = robot.jacobian(robot.q("ready"))
    >>> res = optik.solve(robot, T)
"""

from . import (
    build,
    clik,
    collision,
    constraints,
    conventions,
    geometry,
    joints,
    limits,
    reachability,
    registries,
    robots,
    spatial,
    tasks,
    viewer,
)
from ._clash import ImportNameClashWarning
from ._clash import check as _check_import_name
from ._version import __version__
from ._warmup import warmup
from .build import BuildError
from .collision import DistanceResult, Scene
from .exceptions import (
    FrameNotFoundError,
    GeometryError,
    InvalidInputError,
    InvalidOptionError,
    NoClosedFormError,
    NoCollisionGeometryError,
    NonFiniteError,
    OptikError,
    OptikWarning,
    ShapeError,
    SolverNotFoundError,
    SRDFError,
    UnknownRobotError,
    UnsupportedJointError,
    URDFError,
)
from .limits import (
    Barrier,
    CollisionLimit,
    JointAccelerationLimit,
    JointPositionLimit,
    JointVelocityLimit,
    LinearConstraint,
)
from .model import Joint, KinematicModel
from .problems import Problem, ProblemFileError, load_problem
from .reachability import BasePlacement, ReachabilityMap, place_base, reach
from .registries import (
    backend_names,
    constraint_names,
    limit_names,
    method_names,
    plugin_names,
    robot_names,
    task_names,
)
from .report import Report, compare
from .robot import Robot
from .solvers import BatchResult, IKResult, Status, method_options, solve, solve_all, solve_batch
from .solvers.differential import (
    DiffIK,
    InfeasibleStepError,
    StepResult,
    TrackBatchResult,
    TrackResult,
)
from .solvers.result import History
from .tasks import (
    AxisAlignTask,
    DampingTask,
    FrameTask,
    GradientTask,
    JointCenteringTask,
    JointTask,
    JointVelocityTask,
    LookAtTask,
    LowAccelerationTask,
    ManipulabilityTask,
    PostureTask,
    RelativeFrameTask,
    Task,
)
from .viewer import Viewer, view

__all__ = [
    "AxisAlignTask",
    "Barrier",
    "BasePlacement",
    "BatchResult",
    "BuildError",
    "CollisionLimit",
    "DampingTask",
    "DiffIK",
    "DistanceResult",
    "FrameNotFoundError",
    "FrameTask",
    "GeometryError",
    "GradientTask",
    "History",
    "IKResult",
    "ImportNameClashWarning",
    "InfeasibleStepError",
    "InvalidInputError",
    "InvalidOptionError",
    "Joint",
    "JointAccelerationLimit",
    "JointCenteringTask",
    "JointPositionLimit",
    "JointTask",
    "JointVelocityLimit",
    "JointVelocityTask",
    "KinematicModel",
    "LinearConstraint",
    "LookAtTask",
    "LowAccelerationTask",
    "ManipulabilityTask",
    "NoClosedFormError",
    "NoCollisionGeometryError",
    "NonFiniteError",
    "OptikError",
    "OptikWarning",
    "PostureTask",
    "Problem",
    "ProblemFileError",
    "ReachabilityMap",
    "RelativeFrameTask",
    "Report",
    "Robot",
    "SRDFError",
    "Scene",
    "ShapeError",
    "SolverNotFoundError",
    "Status",
    "StepResult",
    "Task",
    "TrackBatchResult",
    "TrackResult",
    "URDFError",
    "UnknownRobotError",
    "UnsupportedJointError",
    "Viewer",
    "__version__",
    "backend_names",
    "build",
    "clik",
    "collision",
    "compare",
    "constraint_names",
    "constraints",
    "conventions",
    "geometry",
    "joints",
    "limit_names",
    "limits",
    "load_problem",
    "method_names",
    "method_options",
    "place_base",
    "plugin_names",
    "reach",
    "reachability",
    "registries",
    "robot_names",
    "robots",
    "solve",
    "solve_all",
    "solve_batch",
    "spatial",
    "task_names",
    "tasks",
    "view",
    "viewer",
    "warmup",
]

_check_import_name()
