"""elmp: tool-aware neural motion planners for robot arms, trained with analytical policy gradients.

The world model (kinematics, collision spheres, SDFs, point clouds, scenes, tools, problems) is
importable on its own and knows nothing of learning.
"""

import os as _os

# OpenMP threads that finish a parallel region sleep instead of spinning. torch (libgomp) and the
# numba kernels (their own OpenMP pool) otherwise spin against each other and against any other
# process on a small machine: measured on the 2-core box, a batch-1 policy step went from 235 ms
# to 7.9 ms and a batch-64 BC training step from 2.2 s to 1.0 s with this setting, with one other
# job running. Set before torch loads (importing elmp first); an explicit OMP_WAIT_POLICY wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from elmp.api import plan, plan_many  # noqa: E402
from elmp.errors import InputError  # noqa: E402
from elmp.geometry.primitives import Box, Cylinder, Sphere  # noqa: E402
from elmp.geometry.sdf import PackedScenes, pack_scenes, scene_sdf  # noqa: E402
from elmp.problems.io import ProblemSet, load_problems, save_problems  # noqa: E402
from elmp.problems.sampling import ProblemSampler, SamplingConfig, sample_problems  # noqa: E402
from elmp.robot.description import RobotDescription, get_robot, panda  # noqa: E402
from elmp.robot.kinematics import Kinematics  # noqa: E402
from elmp.robot.mesh_checker import MeshCollisionChecker, mesh_checker  # noqa: E402
from elmp.robot.model import RobotModel, pack_tool_spheres  # noqa: E402
from elmp.scenes import ENVIRONMENTS, TRAINING_ENVS, UNSEEN_ENVS, sample_environment  # noqa: E402
from elmp.tools import TOOL_FAMILIES, Tool, make_tool, sample_tool  # noqa: E402
from elmp.types import PlanStatus, Pose, Problem, Scene, Trajectory  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "Box",
    "Cylinder",
    "ENVIRONMENTS",
    "InputError",
    "Kinematics",
    "MeshCollisionChecker",
    "PackedScenes",
    "PlanStatus",
    "Pose",
    "Problem",
    "ProblemSampler",
    "ProblemSet",
    "RobotDescription",
    "RobotModel",
    "SamplingConfig",
    "Scene",
    "Sphere",
    "TOOL_FAMILIES",
    "TRAINING_ENVS",
    "Tool",
    "Trajectory",
    "UNSEEN_ENVS",
    "get_robot",
    "load_problems",
    "make_tool",
    "mesh_checker",
    "pack_scenes",
    "pack_tool_spheres",
    "panda",
    "plan",
    "plan_many",
    "sample_environment",
    "sample_problems",
    "sample_tool",
    "save_problems",
    "scene_sdf",
    "__version__",
]
