"""elmp: tool-aware neural motion planners for robot arms, trained with analytical policy gradients.

The world model (kinematics, collision spheres, SDFs, point clouds, scenes, tools, problems) is
importable on its own and knows nothing of learning.
"""

import os as _os

# OpenMP threads that finish a parallel region sleep instead of spinning. torch (libgomp) and the
# numba kernels (their own OpenMP pool) otherwise spin against each other and against any other
# process on a small machine, which slows both by large factors (reports/house/README.md, "Measurements
# behind the code"). Set before torch loads (importing elmp first); an explicit OMP_WAIT_POLICY wins.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: the public API, imported on first use (PEP 562): `import elmp` and the CLI stay light (no torch
#: until something needs it; `elmp --help` in well under a second)
_LAZY = {
    "Box": "elmp.geometry.primitives",
    "Client": "elmp.serve",
    "Cylinder": "elmp.geometry.primitives",
    "ENVIRONMENTS": "elmp.scenes",
    "InputError": "elmp.errors",
    "Kinematics": "elmp.robot.kinematics",
    "MeshCollisionChecker": "elmp.robot.mesh_checker",
    "PackedScenes": "elmp.geometry.sdf",
    "PlanStatus": "elmp.types",
    "Pose": "elmp.types",
    "Problem": "elmp.types",
    "ProblemSampler": "elmp.problems.sampling",
    "ProblemSet": "elmp.problems.io",
    "RobotDescription": "elmp.robot.description",
    "default_robot": "elmp.robot.description",
    "use_robot": "elmp.robot.description",
    "RobotModel": "elmp.robot.model",
    "SamplingConfig": "elmp.problems.sampling",
    "Scene": "elmp.types",
    "Sphere": "elmp.geometry.primitives",
    "TOOL_FAMILIES": "elmp.tools",
    "TRAINING_ENVS": "elmp.scenes",
    "Tool": "elmp.tools",
    "Trajectory": "elmp.types",
    "UNSEEN_ENVS": "elmp.scenes",
    "get_robot": "elmp.robot.description",
    "load_problems": "elmp.problems.io",
    "make_tool": "elmp.tools",
    "mesh_checker": "elmp.robot.mesh_checker",
    "pack_scenes": "elmp.geometry.sdf",
    "pack_tool_spheres": "elmp.robot.model",
    "panda": "elmp.robot.description",
    "plan": "elmp.api",
    "plan_many": "elmp.api",
    "sample_environment": "elmp.scenes",
    "sample_problems": "elmp.problems.sampling",
    "sample_tool": "elmp.tools",
    "save_problems": "elmp.problems.io",
    "scene_sdf": "elmp.geometry.sdf",
}


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'elmp' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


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
    "default_robot",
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
    "use_robot",
    "__version__",
]
