"""The numba planning checker: the same numbers as the torch sphere model, and safe edges."""

import numpy as np
import pytest
import torch

from elmp.geometry.sdf import pack_scenes
from elmp.problems.sampling import sample_problems
from elmp.robot.model import pack_tool_spheres
from elmp.robot.sphere_checker import SphereChecker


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


def test_per_sphere_distances_equal_the_torch_sphere_model(problem, checker, model, random_q):
    """distances_many: every sphere's distance in the torch model's order (base spheres far), the
    self minimum and the TCP, as RobotModel computes them -- with the tool and without."""
    q = torch.as_tensor(random_q)
    f = model.frames(q)
    n = len(q)
    packed = pack_scenes([problem.scene], torch.float64).index(torch.zeros(n, dtype=torch.long))
    for tool in (problem.tool, None):
        ts = None if tool is None else pack_tool_spheres([tool], torch.float64).expand(n, -1, -1)
        want = model.env_distance(f, packed, ts).numpy()
        env, selfd, tcp = SphereChecker(problem.scene, tool).distances_many(random_q)
        k = model.num_robot_spheres + (0 if tool is None else len(tool.spheres))
        assert env.shape == (n, k)
        base = want[:, :k] > 1e3
        assert base.any() and (env[base] > 1e8).all()
        np.testing.assert_allclose(env[~base], want[:, :k][~base], atol=1e-12)
        np.testing.assert_allclose(selfd, model.self_distance(f, ts).amin(1).numpy(), atol=1e-12)
        np.testing.assert_allclose(tcp, model.tcp(f)[:, :3, 3].numpy(), atol=1e-12)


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


_GRAZE = """
import numpy as np
from elmp.robot.sphere_checker import SphereChecker
from elmp.geometry.primitives import primitive_from_dict
from elmp.types import Scene

q0 = np.array([0.0, 0.3, 0.0, -1.8, 0.0, 2.0, 0.785])
qa, qb = q0 - [0.5, 0, 0, 0, 0, 0, 0], q0 + [0.5, 0, 0, 0, 0, 0, 0]  # the arm sweeps past a wall
ts = np.linspace(0, 1, 801)  # the closest approach is at t = 0.5 (joint 1 at 0), on the grid

def checker(x):
    wall = primitive_from_dict({"type": "box", "center": [x + 0.05, 0.0, 0.5], "quaternion": [1, 0, 0, 0],
                                "half_extents": [0.05, 1.5, 1.0]}, "wall")
    return SphereChecker(Scene((wall,)), None, env_margin=0.0)

lo, hi = 0.2, 1.5  # bisection on the wall's x until the edge grazes it within 1e-15 m
for _ in range(80):
    x = 0.5 * (lo + hi)
    c = checker(x)
    e = min(c.clearances(qa + t * (qb - qa))[0] for t in ts)
    if e > 0:
        hi = x
    else:
        lo = x
    if 0 < e < 1e-15:
        break
assert 0 < e < 1e-15, e
print(c.motion_valid(qa, qb) in (True, False), checker(x).motion_valid(qa, qb) == c.motion_valid(qa, qb))
"""


def test_motion_check_at_zero_margin_ends_on_an_edge_that_grazes_an_obstacle():
    """Conservative advancement steps by the clearance: at margin 0 (near-contact planning) an edge
    that grazes a wall within 1e-15 m made steps below the resolution of t, and the check never
    ended (it hung a hybrid run on the hard set). The resolution floor ends it. In a subprocess,
    so that a regression fails here instead of hanging the suite."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _GRAZE], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["True", "True"]  # it ends, with the same verdict every time
