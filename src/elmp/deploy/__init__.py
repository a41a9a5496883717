"""Closed-loop deployment (the paper's setup): a simulated depth camera, robot self-filtering, a safety filter,
scripted moving obstacles and the MPC-style loop that ties them to a policy checkpoint.

Data flow per run (:func:`run_closed_loop`)::

    true world (scene + moving obstacles + robot at q) ──render──▶ depth images ──back-project──▶ cloud
    cloud ──self filter (robot/tool spheres at q)──▶ scene cloud ──voxel + FPS resample──▶ observation
    observation ──policy──▶ q_next ──safety filter──▶ q_next or hold ──3 waypoints──▶ position controller
    executed waypoints ──mesh checker vs the true scene at each waypoint's time──▶ success / collision
"""

from elmp.deploy.camera import (
    BACKGROUND,
    ROBOT_LABEL,
    SCENE_LABEL,
    CameraConfig,
    Capture,
    DepthFrame,
    Intrinsics,
    SimWorld,
    apply_sensor_model,
    back_project,
    capture,
    default_cameras,
    edge_filter,
    look_at,
)
from elmp.deploy.loop import (
    DeployResult,
    LoopEvent,
    Perception,
    PositionController,
    SimulatedController,
    bare_policy_latency,
    crossing_obstacle,
    deploy_problems,
    deployment_summary,
    ground_truth_collisions,
    latency_summary,
    perceive,
    run_closed_loop,
    scene_cloud,
    summary_text,
    voxel_downsample,
)
from elmp.deploy.obstacles import CircularMotion, LinearMotion, MovingObstacle, crossing_sphere, scene_at
from elmp.deploy.safety import REASONS, SafetyConfig, SafetyDecision, SafetyFilter
from elmp.deploy.self_filter import SelfFilter
from elmp.policy.checkpoint import load_policy

__all__ = [
    "BACKGROUND",
    "REASONS",
    "ROBOT_LABEL",
    "SCENE_LABEL",
    "CameraConfig",
    "Capture",
    "CircularMotion",
    "DeployResult",
    "DepthFrame",
    "Intrinsics",
    "LinearMotion",
    "LoopEvent",
    "MovingObstacle",
    "Perception",
    "PositionController",
    "SafetyConfig",
    "SafetyDecision",
    "SafetyFilter",
    "SelfFilter",
    "SimWorld",
    "SimulatedController",
    "apply_sensor_model",
    "back_project",
    "bare_policy_latency",
    "capture",
    "crossing_obstacle",
    "crossing_sphere",
    "default_cameras",
    "deploy_problems",
    "deployment_summary",
    "edge_filter",
    "ground_truth_collisions",
    "latency_summary",
    "look_at",
    "perceive",
    "load_policy",
    "run_closed_loop",
    "scene_at",
    "scene_cloud",
    "summary_text",
    "voxel_downsample",
]
