import os

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch loads: see elmp/__init__.py

import types  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

GENERATED_SPEC = ("mixed", 8, 7)  # env, n, seed of the `generated` expert file


def pytest_configure(config):
    # the tests run small tensors: one intra-op thread is faster than two that spin against each
    # other (and against whatever else the 2-core machine runs); up to 10x on a loaded machine
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def robot():
    from elmp.robot.description import panda

    return panda()


@pytest.fixture(scope="session")
def model(robot):
    import torch

    from elmp.robot.model import RobotModel

    return RobotModel(robot, torch.float64)


@pytest.fixture(scope="session")
def checker(robot):
    from elmp.robot.mesh_checker import mesh_checker

    return mesh_checker(robot)


@pytest.fixture(scope="session")
def random_q(robot):
    rng = np.random.default_rng(1234)
    return rng.uniform(robot.lower, robot.upper, size=(200, robot.dof))


@pytest.fixture(scope="session")
def bullet(robot):
    """A pybullet DIRECT client with the Panda loaded; yields (client, body, link index by name)."""
    import pybullet as pb

    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(robot.urdf_path, useFixedBase=True, physicsClientId=cid)
    names = {
        pb.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
        for j in range(pb.getNumJoints(body, physicsClientId=cid))
    }
    yield cid, body, names
    pb.disconnect(cid)


@pytest.fixture(scope="session")
def generated(tmp_path_factory):
    """A small real expert file (8 mixed problems, 2 workers, shards of 3), with its summary."""
    from elmp.data.generate import GenerateConfig, SampleSpec, generate

    out = tmp_path_factory.mktemp("gen") / "d.h5"
    env, n, seed = GENERATED_SPEC
    summary = generate(SampleSpec(env, n, seed=seed), str(out), GenerateConfig(workers=2, shard_size=3), progress=False)
    return out, summary


def kill_and_rerun(cmd, out, seed: int, timeout: float = 600) -> int:
    """Run ``cmd`` (argv) to completion after SIGKILLing a first run of it at a random moment
    (``seed``) once ``out`` exists — mid-step or mid-write — and return the step that first
    run's checkpoint had reached (the caller asserts it was really interrupted)."""
    import random
    import signal
    import subprocess
    import time

    from elmp.policy.checkpoint import load_checkpoint

    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)  # fmt: skip
    t0 = time.time()
    while not os.path.exists(out) and time.time() - t0 < timeout / 2:  # it has started writing checkpoints
        time.sleep(0.02)
    time.sleep(random.Random(seed).uniform(0.0, 0.3))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = load_checkpoint(str(out))["step"]
    subprocess.run(cmd, env=env, check=True, capture_output=True, timeout=timeout)
    return killed_at


@pytest.fixture(scope="session")
def killed_run():
    """:func:`kill_and_rerun`, for the crash tests of train-bc and finetune."""
    return kill_and_rerun


# --------------------------------------------------------------------------- small hand-made problems
# shared by the verification and planning tests (the `h` fixture)
Q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])
Q1 = Q0 + np.array([1.0, 0.2, 0.0, 0.2, 0.0, 0.0, 0.0])


def tcp_target(q) -> dict:
    """The TCP pose of configuration q as a problem's ``target``."""
    from elmp.geometry.transforms import matrix_to_quat_np
    from elmp.robot.model import robot_model

    m = robot_model(torch.float64)
    T = m.tcp(m.frames(torch.as_tensor(np.asarray(q, dtype=np.float64)[None]))).numpy()[0]
    return {"position": T[:3, 3].tolist(), "quaternion": matrix_to_quat_np(T[:3, :3]).tolist()}


def problem(obstacles=(), start=Q0, goal=Q1, pid="v-0", target=None, goal_configuration=False):
    from elmp.types import Problem

    d = {"id": pid, "env": "tabletop", "scene": {"obstacles": list(obstacles)}, "tool": None,
         "start": list(start), "target": target or tcp_target(goal)}  # fmt: skip
    if goal_configuration:
        d["goal_configuration"] = list(goal)
    return Problem.from_dict(d)


def wall_at(q, name="wall", half=0.03) -> dict:
    """A box around the TCP at configuration q (a path through q collides there)."""
    t = tcp_target(q)["position"]
    return {"type": "box", "name": name, "center": t, "quaternion": [1, 0, 0, 0], "half_extents": [half] * 3}


def line(a, b, n=20) -> np.ndarray:
    s = np.linspace(0, 1, n)[:, None]
    return (1 - s) * np.asarray(a) + s * np.asarray(b)


@pytest.fixture(scope="session")
def h():
    """Q0, Q1 and the helpers above, as one namespace."""
    return types.SimpleNamespace(Q0=Q0, Q1=Q1, tcp_target=tcp_target, problem=problem, wall_at=wall_at, line=line)
