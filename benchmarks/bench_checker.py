"""Planning collision checker cost per state and per edge, against the torch sphere model.

Same scene, tool and configurations for every path: the torch RobotModel at batch 1 (the
baseline, SPEC §3 measured ≈1.4 ms per state through a Python callback), the numba checker called
from Python, the numba checker in a batch, and the numba checker as OMPL's validity callback
(C++ → Python → numba, as the planners use it). Edges: conservative advancement vs the fixed
resolution it replaces. Then the same scene as a point cloud (points sampled on its primitives,
:mod:`elmp.geometry.cloud`) beside the primitives, per state and per edge, on the same
configurations. Ompl crashes at interpreter exit, so the script ends with os._exit. Run:

    python benchmarks/bench_checker.py
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import torch


def per_call(fn, items, reps=1) -> float:
    fn(items[0])
    t0 = time.perf_counter()
    for _ in range(reps):
        for x in items:
            fn(x)
    return (time.perf_counter() - t0) / (reps * len(items))


def main():
    from elmp.geometry.sdf import pack_scenes
    from elmp.problems.sampling import sample_problems
    from elmp.robot.model import RobotModel, pack_tool_spheres
    from elmp.robot.sphere_checker import SphereChecker, _motion_valid_fixed

    p = sample_problems("cubby", 1, seed=3)[0]
    c = SphereChecker(p.scene, p.tool)
    rng = np.random.default_rng(0)
    Q = rng.uniform(c.lower, c.upper, (4000, 7))
    free = Q[c.valid_many(Q)][:500]
    model = RobotModel(dtype=torch.float32)
    packed, ts = pack_scenes([p.scene]), pack_tool_spheres([p.tool])

    def torch_one(q):
        with torch.no_grad():
            model.collision_free(torch.as_tensor(q[None], dtype=torch.float32), packed, ts, 0.01)

    t_torch = per_call(torch_one, free[:100])
    t_py = per_call(c.valid_in_bounds, free)
    t0 = time.perf_counter()
    c.valid_many(free)
    t_batch = (time.perf_counter() - t0) / len(free)

    from ompl import base as ob

    space = ob.RealVectorStateSpace(7)
    b = ob.RealVectorBounds(7)
    for i in range(7):
        b.setLow(i, float(c.lower[i]))
        b.setHigh(i, float(c.upper[i]))
    space.setBounds(b)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(
        ob.StateValidityCheckerFn(lambda s: bool(c.valid_in_bounds(np.array([s[i] for i in range(7)]))))
    )
    si.setup()
    states = []
    for q in free:
        s = ob.State(space)
        for i in range(7):
            s[i] = float(q[i])
        states.append(s)
    t_ompl = per_call(lambda s: si.isValid(s()), states)
    print("per collision-free state (cubby scene, random tool):")
    for name, t in (
        ("torch RobotModel, batch 1 (baseline)", t_torch),
        ("numba, one call from Python", t_py),
        ("numba, batched", t_batch),
        ("numba through OMPL's validity callback", t_ompl),
    ):
        print(f"  {name:42s} {1e6 * t:9.1f} µs   {t_torch / t:7.1f}x baseline")
    edges = [(a, np.clip(a + rng.normal(0, 0.6, 7), c.lower, c.upper)) for a in free[:200]]
    t_ca = per_call(lambda e: c.motion_valid(*e), edges)
    t_fixed = per_call(
        lambda e: _motion_valid_fixed(e[0], e[1], c.edge_steps(*e), c.kin, c.sph, c.scene, c.env_margin, c.self_margin),
        edges,
    )
    print(
        f"per edge (N(0, 0.6) rad steps): conservative advancement {1e3 * t_ca:.2f} ms, "
        f"fixed resolution {1e3 * t_fixed:.2f} ms ({t_fixed / t_ca:.1f}x)"
    )
    from elmp.geometry.cloud import PointCloud
    from elmp.types import Scene

    print("the same scene as a point cloud (points on its primitives; same configurations and edges):")
    for n in (2_000, 20_000, 200_000):
        cloud = PointCloud(p.scene.sample_surface(n, np.random.default_rng(1)))
        cc = SphereChecker(Scene((), {}, cloud), p.tool)
        t_state = per_call(cc.valid_in_bounds, free)
        t_edge = per_call(lambda e, cc=cc: cc.motion_valid(*e), edges)
        print(
            f"  {n:7d} points (radius {1e3 * cloud.radius:4.1f} mm): {1e6 * t_state:7.1f} µs per state "
            f"({t_state / t_py:4.2f}x the primitives'), {1e3 * t_edge:6.2f} ms per edge ({t_edge / t_ca:4.2f}x)"
        )


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)
