"""Sampled problems: feasible, collision-free under both checkers, deterministic, hard ones near obstacles."""

import numpy as np
import pytest
import torch

from elmp.errors import InputError
from elmp.geometry.sdf import pack_scenes
from elmp.problems.sampling import ProblemSampler, sample_problems
from elmp.robot.model import pack_tool_spheres
from elmp.scenes import ENVIRONMENTS

N_PER_ENV = 6


@pytest.fixture(scope="module")
def sampler():
    return ProblemSampler()


@pytest.fixture(scope="module")
def problems(sampler):
    return {env: sample_problems(env, N_PER_ENV, seed=11, sampler=sampler) for env in ENVIRONMENTS}


def _tcp(model, q):
    return model.tcp(model.frames(torch.as_tensor(np.asarray(q)[None], dtype=model.dtype)))[0].numpy()


@pytest.mark.parametrize("env", sorted(ENVIRONMENTS))
def test_start_and_target_collision_free_under_mesh_check(env, problems, checker, robot):
    for p in problems[env]:
        assert p.env == env and p.tool is not None
        robot.check_within_limits(p.start)
        robot.check_within_limits(p.goal_configuration)
        for q in (p.start, p.goal_configuration):
            rep = checker.check(q, p.scene, p.tool)
            assert rep.free, (p.id, rep)


@pytest.mark.parametrize("env", sorted(ENVIRONMENTS))
def test_target_is_reached_by_goal_configuration_and_clear_under_spheres(env, problems, model):
    for p in problems[env]:
        T = _tcp(model, p.goal_configuration)
        np.testing.assert_allclose(T, p.target.matrix, atol=1e-6)
        f = model.frames(torch.as_tensor([p.goal_configuration, p.start], dtype=model.dtype))
        packed = pack_scenes([p.scene, p.scene], model.dtype)
        ts = pack_tool_spheres([p.tool, p.tool], model.dtype)
        assert model.env_distance(f, packed, ts).amin() > 0.01 - 1e-6
        assert model.self_distance(f, ts).amin() > 0
        # start and target differ
        assert np.linalg.norm(_tcp(model, p.start)[:3, 3] - T[:3, 3]) > 0.1


def test_deterministic_in_seed(sampler):
    a = sample_problems("cubby", 2, seed=5, sampler=sampler)
    b = sample_problems("cubby", 2, seed=5, sampler=sampler)
    c = sample_problems("cubby", 2, seed=6, sampler=sampler)
    assert [p.to_dict() for p in a] == [p.to_dict() for p in b]
    assert a[0].start != c[0].start
    assert [p.id for p in a] == ["cubby-5-000000", "cubby-5-000001"]


def test_mixed_cycles_training_families(sampler):
    ps = sample_problems("mixed", 3, seed=1, sampler=sampler)
    assert [p.env for p in ps] == ["tabletop", "cubby", "dresser"]


def test_named_tool_and_no_tool(sampler, checker):
    p = sample_problems("tabletop", 1, seed=2, tool="wrench-3", sampler=sampler)[0]
    assert p.tool.name == "wrench-3"
    q = sample_problems("bin", 1, seed=2, tool="none", sampler=sampler)[0]
    assert q.tool is None and checker.check(q.goal_configuration, q.scene).free


def test_hard_problems_put_tool_or_gripper_near_obstacles(sampler, model, checker):
    ps = sample_problems("tabletop", 4, seed=3, hard=True, sampler=sampler)
    for p in ps:
        assert p.hard
        f = model.frames(torch.as_tensor([p.goal_configuration], dtype=model.dtype))
        env = model.env_distance(f, pack_scenes([p.scene], model.dtype), pack_tool_spheres([p.tool], model.dtype))[0]
        links = model.spheres.links
        gripper = [i for i, k in enumerate(model.spheres.link) if links[k] in sampler.robot.gripper_links]
        arm = [i for i, k in enumerate(model.spheres.link) if links[k] not in sampler.robot.gripper_links]
        tip = torch.cat([env[gripper], env[model.num_robot_spheres :]]).amin()
        assert -0.03 - 1e-6 <= tip <= 0.10 + 1e-6
        assert env[arm].amin() > 0.01 - 1e-6
        rep = checker.check(p.goal_configuration, p.scene, None)
        assert not rep.self
        assert all(body in sampler.robot.gripper_links for body, _ in rep.env_pairs)
        assert checker.check(p.start, p.scene, p.tool).free


def test_unknown_env_is_an_input_error():
    with pytest.raises(InputError, match="env"):
        sample_problems("kitchen", 1, seed=0)


def test_sampling_reproduces_the_golden_problems(sampler):
    """The problems of fixed seeds do not change (the benchmark sets are regenerated from seeds):
    these were sampled by the torch float32 sphere model before sampling moved to the compiled one."""
    import json
    from pathlib import Path

    golden = json.loads((Path(__file__).parents[1] / "fixtures" / "golden_problems.json").read_text())
    for s in golden["sets"]:
        got = sample_problems(s["env"], len(s["problems"]), s["seed"], hard=s["hard"], sampler=sampler)
        for p, g in zip(got, s["problems"]):
            d = p.to_dict()
            assert d["id"] == g["id"] and (p.tool.name if p.tool else None) == g["tool"]
            for k in ("start", "goal_configuration"):
                np.testing.assert_allclose(d[k], g[k], atol=1e-9, err_msg=f"{g['id']} {k}")
            np.testing.assert_allclose(p.target.matrix, type(p.target).from_dict(g["target"]).matrix, atol=1e-9)


def test_sampling_does_not_import_torch(tmp_path):
    """`elmp problems` starts in well under torch's own import time: nothing on its path imports torch."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "class Block:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'torch' or name.startswith('torch.'):\n"
        "            raise ImportError('torch imported by sampling')\n"
        "sys.meta_path.insert(0, Block())\n"
        "from elmp.cli import main\n"
        f"sys.exit(main(['problems', '--env', 'cubby', '--n', '1', '--seed', '3', '--hard',"
        f" '--out', r'{tmp_path}/p.json']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (tmp_path / "p.json").exists()


def test_a_family_the_robot_cannot_serve_is_one_clear_error_naming_env():
    from elmp.errors import InputError
    from elmp.problems.sampling import ProblemSampler, SamplingConfig

    sampler = ProblemSampler(config=SamplingConfig(max_scenes=0))  # (no scene to try: as if none fitted)
    with pytest.raises(InputError, match="could not sample a tabletop problem .*reach") as e:
        sampler.sample("tabletop", np.random.default_rng(0), problem_id="tabletop-1-000000")
    assert e.value.field == "env" and "tabletop-1-000000" in str(e.value)
