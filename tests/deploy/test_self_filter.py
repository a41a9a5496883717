"""Self-filtering: on rendered frames (ground truth from pybullet's segmentation mask) the robot's and
the held tool's points go, the scene's stay; the fast mask agrees with the exact distances."""

import numpy as np
import pytest
import torch

from elmp.deploy.camera import ROBOT_LABEL, SCENE_LABEL, SimWorld, capture, default_cameras
from elmp.deploy.self_filter import DEFAULT_MARGIN, SelfFilter
from elmp.errors import InputError
from elmp.geometry.primitives import Box, Cylinder
from elmp.robot.model import RobotModel
from elmp.tools.tool import Tool
from elmp.types import Scene

HAMMER = Tool("hammer", (Box((0.0, 0.0, 0.1), (1.0, 0, 0, 0), (0.012, 0.012, 0.1)),
                         Box((0.0, 0.0, 0.2), (1.0, 0, 0, 0), (0.05, 0.02, 0.02))))  # fmt: skip
SCENE = Scene((
    Box((0.7, 0.0, 0.1), (1.0, 0, 0, 0), (0.35, 0.6, 0.02), "table"),
    Box((0.55, 0.25, 0.2), (0.9659258, 0, 0, 0.258819), (0.04, 0.05, 0.08), "box"),
    Cylinder((0.75, -0.25, 0.22), (1.0, 0, 0, 0), 0.05, 0.2, "can"),
    Box((0.95, 0.0, 0.4), (1.0, 0, 0, 0), (0.02, 0.5, 0.3), "wall"),
))  # fmt: skip
CONFIGS = [
    np.array([-0.018, -0.760, 0.020, -2.342, 0.030, 1.541, 0.753]),  # neutral
    np.array([0.5, 0.3, 0.0, -1.8, 0.0, 2.2, 0.8]),  # reaching forward, tool down near the table
    np.array([-0.6, 0.1, 0.3, -2.0, 0.4, 2.6, -0.3]),
]


@pytest.fixture(scope="module")
def setup():
    torch.set_num_threads(1)
    w = SimWorld()
    w.set_problem(SCENE, HAMMER)
    yield w, RobotModel()
    w.close()


def tool_points_mask(model, q, pts, tol=1e-3):
    """Ground truth for the tool alone: points within tol of its primitives at q's TCP."""
    T = model.tcp(model.frames(torch.as_tensor(q[None], dtype=model.dtype)))[0].double().numpy()
    local = (pts - T[:3, 3]) @ T[:3, :3]
    return np.abs(HAMMER.sdf(local)) < tol


@pytest.mark.parametrize("noise", [0.0, 0.003])
def test_removes_robot_and_tool_points_keeps_scene(setup, noise):
    world, model = setup
    f = SelfFilter(model, HAMMER)
    cams = default_cameras(noise_std=noise)
    robot_total = scene_total = robot_left = scene_kept = tool_total = tool_left = 0
    for k, q in enumerate(CONFIGS):
        world.set_state(q)
        cap = capture(world, cams, np.random.default_rng(k))
        keep = f.mask(cap.points, q)
        rob, sc = cap.labels == ROBOT_LABEL, cap.labels == SCENE_LABEL
        tool = tool_points_mask(model, q, cap.points) & rob
        robot_total += rob.sum()
        robot_left += (rob & keep).sum()
        scene_total += sc.sum()
        scene_kept += (sc & keep).sum()
        tool_total += tool.sum()
        tool_left += (tool & keep).sum()
    assert robot_total > 3000 and scene_total > 10000 and (noise > 0 or tool_total > 100)
    assert robot_left <= 0.01 * robot_total, (robot_left, robot_total)  # >= 99 % of the robot's points removed
    assert scene_kept >= 0.95 * scene_total, (scene_kept, scene_total)  # >= 95 % of the scene's kept
    assert tool_left <= 0.01 * max(tool_total, 1)


def test_without_the_tool_its_points_survive(setup):
    """The held tool is only filtered when the filter knows it (its spheres join the robot's)."""
    world, model = setup
    q = CONFIGS[0]
    world.set_state(q)
    cap = capture(world, default_cameras(), np.random.default_rng(0))
    tool = tool_points_mask(model, q, cap.points) & (cap.labels == ROBOT_LABEL)
    assert tool.sum() > 30
    far_tool = tool & (SelfFilter(model, None, 0.0).distances(cap.points, q) > DEFAULT_MARGIN)
    assert far_tool.sum() > 30  # the tool's head lies beyond the margin of the hand's spheres
    assert SelfFilter(model, None).mask(cap.points, q)[far_tool].all()
    assert not SelfFilter(model, HAMMER).mask(cap.points, q)[far_tool].any()


def test_fast_mask_agrees_with_exact_distances(setup):
    _, model = setup
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.6, -0.8, -0.1], [1.0, 0.8, 1.3], (20000, 3))
    for q in CONFIGS:
        f = SelfFilter(model, HAMMER, margin=0.03)
        d = f.distances(pts, q)
        np.testing.assert_array_equal(f.mask(pts, q), d >= 0.03)
        assert (d < 0.03).sum() > 100
    assert f(pts, CONFIGS[0]).shape == (int(f.mask(pts, CONFIGS[0]).sum()), 3)
    assert f.mask(np.zeros((0, 3)), CONFIGS[0]).shape == (0,)


def test_bad_input_names_the_field(setup):
    _, model = setup
    f = SelfFilter(model)
    q = CONFIGS[0].copy()
    q[2] = np.nan
    with pytest.raises(InputError) as e:
        f.mask(np.zeros((3, 3)), q)
    assert e.value.field == "q[2]"
    with pytest.raises(InputError) as e:
        f.mask(np.zeros((3, 2)), CONFIGS[0])
    assert e.value.field == "cloud"
    with pytest.raises(InputError) as e:
        f.mask(np.array([[0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]]), CONFIGS[0])
    assert e.value.field == "cloud[1]"
    with pytest.raises(InputError) as e:
        SelfFilter(model, margin=-0.01)
    assert e.value.field == "self_filter.margin"
