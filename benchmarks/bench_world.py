"""World-model throughput: FK, FK + spheres + scene SDF, against pybullet and pytorch-kinematics.

Prints configurations per second for each path at batch 1, 64 and 4096, and the ratio to
pybullet measured in the same run (pybullet: resetJointState ×9 + getLinkStates per
configuration, the usual way to get link poses out of it; and pybullet's own closest-point
query against the same scene as the collision baseline). Run:

    python benchmarks/bench_world.py [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def rate(fn, n_items: int, min_time: float) -> float:
    fn()  # warm-up
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        dt = time.perf_counter() - t0
        if dt >= min_time:
            return reps * n_items / dt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    min_time = 0.3 if args.quick else 1.5
    torch.set_num_threads(max(1, torch.get_num_threads()))

    import pybullet as pb
    import pytorch_kinematics as pk

    from elmp.geometry.sdf import pack_scenes
    from elmp.robot.description import panda
    from elmp.robot.model import RobotModel, pack_tool_spheres
    from elmp.scenes import sample_environment
    from elmp.tools import sample_tool

    robot = panda()
    model = RobotModel(robot, torch.float32)
    rng = np.random.default_rng(0)
    scene = sample_environment("tabletop", rng).scene
    tool = sample_tool(rng)
    Q = rng.uniform(robot.lower, robot.upper, size=(4096, 7))

    # pybullet baseline, per configuration
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(robot.urdf_path, useFixedBase=True, physicsClientId=cid)
    nj = pb.getNumJoints(body, physicsClientId=cid)
    for o in scene.obstacles:
        if o.type == "box":
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=o.half_extents, physicsClientId=cid)
        elif o.type == "cylinder":
            shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=o.radius, height=o.height, physicsClientId=cid)
        else:
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=o.radius, physicsClientId=cid)
        w, x, y, z = o.quaternion
        pb.createMultiBody(0, shape, basePosition=o.center, baseOrientation=(x, y, z, w), physicsClientId=cid)
    k = [0]

    def bullet_fk():
        q = Q[k[0] % 4096]
        k[0] += 1
        for j in range(7):
            pb.resetJointState(body, j, q[j], physicsClientId=cid)
        pb.getLinkStates(body, list(range(nj)), computeForwardKinematics=True, physicsClientId=cid)

    def bullet_collide():
        bullet_fk()
        pb.performCollisionDetection(physicsClientId=cid)
        pb.getContactPoints(bodyA=body, physicsClientId=cid)

    r_bullet_fk = rate(bullet_fk, 1, min_time)
    r_bullet_col = rate(bullet_collide, 1, min_time)
    print(f"pybullet FK (reset + getLinkStates): {r_bullet_fk:10.0f} configs/s")
    print(f"pybullet FK + collision detection:   {r_bullet_col:10.0f} configs/s")

    with open(robot.urdf_path, encoding="utf-8") as f:
        chain = pk.build_chain_from_urdf(f.read())
    packed1 = pack_scenes([scene])
    tsph1 = pack_tool_spheres([tool])
    print(f"{'batch':>6} {'path':32s} {'configs/s':>12} {'x pybullet':>11}")
    for B in (1, 64, 4096):
        q = torch.as_tensor(Q[:B], dtype=torch.float32)
        qpk = torch.cat([q, torch.full((B, 2), 0.04)], 1)
        packed = packed1.index(torch.zeros(B, dtype=torch.long))
        tsph = tsph1.expand(B, -1, -1)

        def ours_fk():
            with torch.no_grad():
                model.frames(q)

        def pk_fk():
            with torch.no_grad():
                chain.forward_kinematics(qpk)

        def ours_full():
            with torch.no_grad():
                f = model.frames(q)
                model.env_distance(f, packed, tsph)
                model.self_distance(f, tsph)

        for name, fn, base in (
            ("elmp FK", ours_fk, r_bullet_fk),
            ("pytorch-kinematics FK", pk_fk, r_bullet_fk),
            ("elmp FK+spheres+SDF+self", ours_full, r_bullet_col),
        ):
            r = rate(fn, B, min_time)
            print(f"{B:6d} {name:32s} {r:12.0f} {r / base:11.2f}")
    n_obs = len(scene.obstacles)
    print(
        f"(tabletop scene with {n_obs} obstacles, tool {tool.name} with {len(tool.spheres)} spheres, "
        f"{model.num_robot_spheres} robot spheres, torch threads {torch.get_num_threads()})"
    )


if __name__ == "__main__":
    main()
