"""The numba planning checker: the same numbers as the torch sphere model, and safe edges."""

import numpy as np
import pytest
import torch

from elmp.experts.checker import SphereChecker
from elmp.geometry.sdf import pack_scenes
from elmp.problems.sampling import sample_problems
from elmp.robot.model import pack_tool_spheres


@pytest.fixture(scope="module")
def problem():
    return sample_problems("cubby", 1, seed=3)[0]


@pytest.fixture(scope="module")
def checker(problem):
    return SphereChecker(problem.scene, problem.tool)


def test_clearances_equal_the_torch_sphere_model(problem, checker, model, random_q):
    q = torch.as_tensor(random_q)
    f = model.frames(q)
    n = len(q)
    packed = pack_scenes([problem.scene], torch.float64).index(torch.zeros(n, dtype=torch.long))
    ts = pack_tool_spheres([problem.tool], torch.float64).expand(n, -1, -1)
    env = model.env_distance(f, packed, ts).amin(1).numpy()
    selfd = model.self_distance(f, ts).amin(1).numpy()
    ours = np.array([checker.clearances(x) for x in random_q])
    np.testing.assert_allclose(ours[:, 0], env, atol=1e-12)
    np.testing.assert_allclose(ours[:, 1], selfd, atol=1e-12)
    np.testing.assert_array_equal(checker.valid_many(random_q), (env > 0.01) & (selfd > 0))


def test_out_of_limits_is_invalid(checker, robot):
    q = robot.neutral.copy()
    q[3] = 0.1  # joint 4 upper limit is -0.0698
    assert not checker.valid(q)
    assert not checker.valid_many(q[None])[0]
    assert not checker.motion_valid(robot.neutral, q)


def _dense(checker, a, b, n=1500):
    ts = np.linspace(0, 1, n)[1:]
    return np.array([checker.clearances(a + t * (b - a)) for t in ts])


def test_valid_edges_keep_clearance_everywhere(checker):
    """Edges the conservative-advancement check accepts keep ≥ (1−f)·margin env clearance and no
    self contact at 1500 densely interpolated states; rejected edges really come too close."""
    rng = np.random.default_rng(0)
    Q = rng.uniform(checker.lower, checker.upper, (4000, 7))
    Q = Q[checker.valid_many(Q)][:60]
    n_valid = n_invalid = 0
    for a in Q:
        b = np.clip(a + rng.normal(0, 0.6, 7), checker.lower, checker.upper)
        ok = checker.motion_valid(a, b)
        dense = _dense(checker, a, b)
        if ok:
            n_valid += 1
            assert dense[:, 0].min() >= (1 - checker.fraction) * checker.env_margin - 1e-9
            assert dense[:, 1].min() > 0
        else:
            n_invalid += 1
            assert dense[:, 0].min() <= checker.env_margin + 1e-6 or dense[:, 1].min() <= 1e-6
    assert n_valid > 10 and n_invalid > 5


def test_pair_reach_excludes_joints_moving_both_links(checker):
    """A pair on link5 and the hand only changes with joints 6 and 7."""
    sm_links = checker.robot.frame_names
    frame = checker.sph[0]
    pairs = checker.sph[3]
    l5 = sm_links.index("panda_link5")
    hand = sm_links.index("panda_hand")
    p = next(k for k, (a, b) in enumerate(pairs) if frame[a] == l5 and frame[b] == hand)
    assert np.all(checker.pair_reach[p, :5] == 0) and np.all(checker.pair_reach[p, 5:] > 0)


def test_bare_gripper_and_empty_scene(problem, model, random_q):
    """No tool (no tool pairs) and no obstacles: still the torch model's numbers."""
    from elmp.types import Scene

    for scene, tool in ((problem.scene, None), (Scene(()), problem.tool)):
        c = SphereChecker(scene, tool)
        q = torch.as_tensor(random_q[:50])
        f = model.frames(q)
        ts = None if tool is None else pack_tool_spheres([tool], torch.float64).expand(50, -1, -1)
        selfd = model.self_distance(f, ts).amin(1).numpy()
        ours = np.array([c.clearances(x) for x in random_q[:50]])
        np.testing.assert_allclose(ours[:, 1], selfd, atol=1e-12)
        if scene.obstacles:
            packed = pack_scenes([scene], torch.float64).index(torch.zeros(50, dtype=torch.long))
            np.testing.assert_allclose(ours[:, 0], model.env_distance(f, packed, ts).amin(1).numpy(), atol=1e-12)
        else:
            assert (ours[:, 0] >= 1e8).all()
