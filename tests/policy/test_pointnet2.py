"""PointNet++ ops against brute-force references (python loops over points)."""

import os

import numpy as np
import pytest
import torch

from elmp.policy.pointnet2 import (
    GlobalSetAbstraction,
    SetAbstraction,
    ball_query,
    ball_query_dense,
    farthest_point_sample,
    group,
    prefix_centres,
    segment_counts,
)


def fps_reference(x: np.ndarray, m: int) -> list[int]:
    idx, d = [0], np.full(len(x), np.inf)
    for _ in range(m - 1):
        d = np.minimum(d, ((x - x[idx[-1]]) ** 2).sum(1))
        idx.append(int(np.argmax(d)))
    return idx


def ball_reference(c: np.ndarray, x: np.ndarray, r: float, k: int) -> list[list[int]]:
    out = []
    for cc in c:
        d2 = ((x - cc) ** 2).sum(1)
        inside = [j for j in range(len(x)) if d2[j] < r * r][:k]
        if not inside:
            inside = [int(np.argmin(d2))]
        out.append(inside + [inside[0]] * (k - len(inside)))
    return out


@pytest.fixture
def cloud():
    g = torch.Generator().manual_seed(0)
    # points on a coarse grid jittered, so no distance sits within float error of a radius
    return torch.rand(2, 300, 3, generator=g, dtype=torch.float64)


def test_fps_matches_reference(cloud):
    ref = [fps_reference(cloud[b].numpy(), 40) for b in range(2)]
    assert farthest_point_sample(cloud, 40).tolist() == ref  # fpsample (CPU)


def test_fps_torch_loop_matches_reference(cloud, monkeypatch):
    import elmp.policy.pointnet2 as pn

    ref = [fps_reference(cloud[b].numpy(), 25) for b in range(2)]
    monkeypatch.setattr(pn, "_use_fpsample", lambda xyz: False)
    assert pn.farthest_point_sample(cloud, 25).tolist() == ref


@pytest.mark.parametrize("radius,k", [(0.2, 8), (0.35, 64), (0.05, 4), (1e-4, 3)])
def test_ball_query_matches_reference(cloud, radius, k):
    c = cloud[:, :30] + 0.01  # centres off the points: radius 1e-4 finds none -> the nearest point
    d2 = torch.cdist(c, cloud)
    assert ((d2 - radius).abs() > 1e-9).all()
    ref = [ball_reference(c[b].numpy(), cloud[b].numpy(), radius, k) for b in range(2)]
    assert ball_query(c, cloud, radius, k).tolist() == ref
    assert ball_query_dense(c, cloud, radius, k).tolist() == ref


def test_ball_query_more_neighbours_asked_than_points():
    x = torch.rand(1, 5, 3, dtype=torch.float64)
    idx = ball_query(x[:, :2], x, 10.0, 8)
    assert idx.tolist() == [[[0, 1, 2, 3, 4, 0, 0, 0]] * 2]
    assert ball_query_dense(x[:, :2], x, 10.0, 8).tolist() == idx.tolist()


def test_ball_query_keeps_the_torch_thread_count():
    """The first ball query starts numba's OpenMP pool, which resets the OpenMP thread count that
    torch shares; a ``--threads 1`` job must stay on one thread (fresh process: the pool starts once)."""
    import subprocess
    import sys

    code = (
        "import torch; torch.set_num_threads(1)\n"
        "import numba\n"
        "from elmp.policy.pointnet2 import ball_query\n"
        "x = torch.rand(64, 4096, 3)\n"  # a launch this large starts the pool (a tiny one may not)
        "ball_query(x[:, :256], x, 0.2, 8)\n"
        "print(torch.get_num_threads(), numba.config.NUMBA_NUM_THREADS)\n"
    )
    env = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.split() == ["1", "2"]


def test_max_pool_takes_amax_only_without_a_gradient():
    from elmp.policy.pointnet2 import max_pool

    x = torch.randn(2, 5, 7, 3, dtype=torch.float64)
    with torch.no_grad():
        torch.testing.assert_close(max_pool(x, 2), x.max(2).values, rtol=0, atol=0)
    xg = x.clone().requires_grad_(True)
    y = max_pool(xg, 2)
    assert y.grad_fn is not None and "Max" in type(y.grad_fn).__name__ and "Amax" not in type(y.grad_fn).__name__
    torch.testing.assert_close(y.detach(), x.max(2).values, rtol=0, atol=0)
    assert torch.autograd.gradcheck(lambda t: max_pool(t, 1), (xg,))


def test_group_is_relative_xyz_then_features(cloud):
    f = torch.randn(2, 300, 5, dtype=torch.float64)
    c = cloud[:, :7]
    idx = ball_query(c, cloud, 0.3, 6)
    g = group(cloud, f, idx, c)
    assert g.shape == (2, 7, 6, 8)
    for b, s, j in [(0, 0, 0), (1, 6, 5), (0, 3, 2)]:
        n = idx[b, s, j]
        torch.testing.assert_close(g[b, s, j, :3], cloud[b, n] - c[b, s])
        torch.testing.assert_close(g[b, s, j, 3:], f[b, n])


def test_set_abstraction_equals_per_centre_loop(cloud):
    torch.manual_seed(0)
    sa = SetAbstraction(10, 0.3, 16, 2, (8, 12)).double()
    f = torch.randn(2, 300, 2, dtype=torch.float64)
    centres = torch.arange(0, 300, 30)
    new_xyz, out = sa(cloud, f, centres)
    for b in range(2):
        for s, ci in enumerate(centres.tolist()):
            nb = ball_reference(cloud[b, ci : ci + 1].numpy(), cloud[b].numpy(), 0.3, 16)[0]
            feats = torch.cat([cloud[b, nb] - cloud[b, ci], f[b, nb]], 1)
            torch.testing.assert_close(out[b, s], sa.mlp(feats).amax(0))
    torch.testing.assert_close(new_xyz, cloud[:, centres])
    # per-batch centre indices and FPS centres give the same op
    _, out2 = sa(cloud, f, centres.expand(2, -1))
    torch.testing.assert_close(out, out2)
    xyz_fps, _ = sa(cloud, f, None)
    assert xyz_fps.shape == (2, 10, 3)


def test_global_set_abstraction_and_gradients_reach_xyz(cloud):
    sa = GlobalSetAbstraction(3, (8, 16)).double()
    xyz = cloud.clone().requires_grad_(True)
    f = torch.randn(2, 300, 3, dtype=torch.float64)
    out = sa(xyz, f)
    assert out.shape == (2, 16)
    torch.testing.assert_close(out[1], sa.mlp(torch.cat([cloud[1], f[1]], 1)).amax(0))
    out.sum().backward()
    assert xyz.grad.abs().sum() > 0


def test_gradcheck_through_grouping(cloud):
    sa = SetAbstraction(4, 0.4, 8, 0, (5,)).double()
    xyz = cloud[:1, :40].clone().requires_grad_(True)
    centres = torch.tensor([0, 10, 20, 30])
    assert torch.autograd.gradcheck(lambda x: sa(x, None, centres)[1], (xyz,), eps=1e-6, atol=1e-5)


def test_prefix_centres_take_proportional_prefixes():
    idx, counts = prefix_centres([1000, 2000, 64], 128)
    assert counts.tolist() == [42, 83, 3] and len(idx) == 128
    assert idx[:42].tolist() == list(range(42)) and idx[42:125].tolist() == list(range(1000, 1083))
    idx2, counts2 = prefix_centres(counts, 32)
    assert counts2.sum() == 32 and (counts2 >= 1).all() and (idx2 < 128).all()
    assert segment_counts([5, 100], 50).tolist() == [2, 48]
    assert segment_counts([1, 1, 100], 3).tolist() == [1, 1, 1]  # every segment gets a centre
    with pytest.raises(ValueError):
        segment_counts([3, 3], 7)
