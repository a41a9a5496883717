"""elmp: tool-aware neural motion planners for robot arms, trained with analytical policy gradients.

The world model (kinematics, collision spheres, SDFs, point clouds, scenes, tools, problems) is
importable on its own and knows nothing of learning.
"""

from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder, Sphere
from elmp.geometry.sdf import PackedScenes, pack_scenes, scene_sdf
from elmp.problems.io import ProblemSet, load_problems, save_problems
from elmp.problems.sampling import ProblemSampler, SamplingConfig, sample_problems
from elmp.robot.description import RobotDescription, get_robot, panda
from elmp.robot.kinematics import Kinematics
from elmp.robot.mesh_checker import MeshCollisionChecker, mesh_checker
from elmp.robot.model import RobotModel, pack_tool_spheres
from elmp.scenes import ENVIRONMENTS, TRAINING_ENVS, UNSEEN_ENVS, sample_environment
from elmp.tools import TOOL_FAMILIES, Tool, make_tool, sample_tool
from elmp.types import Pose, Problem, Scene, Trajectory

__version__ = "0.1.0"

__all__ = [
    "Box",
    "Cylinder",
    "ENVIRONMENTS",
    "InputError",
    "Kinematics",
    "MeshCollisionChecker",
    "PackedScenes",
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
    "sample_environment",
    "sample_problems",
    "sample_tool",
    "save_problems",
    "scene_sdf",
    "__version__",
]
