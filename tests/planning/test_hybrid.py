"""The hybrid planner, stage by stage (policy, selection, refinement, fallback), per-problem
statuses that never stop a batch, and the exit codes of ``elmp plan``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from elmp.cli import main
from elmp.planning.hybrid import HybridConfig, HybridPlanner
from elmp.policy.checkpoint import fresh_checkpoint, save_checkpoint
from elmp.policy.networks import Policy
from elmp.policy.presets import get_preset
from elmp.problems.io import save_problems

TINY = get_preset("tiny")


class StraightNet(nn.Module):
    """A scripted goal-configuration 'policy': a straight joint-space step towards the goal."""

    def __init__(self, builder, step=0.1):
        super().__init__()
        self.b, self.step = builder, step
        self.register_buffer("action_scale", torch.full((7,), 0.05, dtype=torch.float64))

    def forward(self, obs):
        lo, span = self.b._lo, self.b._span
        q = lo + (obs["q_norm"] + 1) / 2 * span
        g = lo + (obs["goal_norm"] + 1) / 2 * span
        return torch.clamp(g - q, -self.step, self.step)


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("hybrid") / "tiny.pt"
    net = TINY.network("elmp")
    from dataclasses import replace

    save_checkpoint(str(path), fresh_checkpoint(replace(net, goal_q=True), TINY.observation, seed=2))
    return str(path)


def scripted(ckpt, **cfg) -> HybridPlanner:
    """The hybrid planner around the StraightNet (without the clearance projection unless asked:
    these tests are about the stages)."""
    cfg.setdefault("clearance", None)
    cfg.setdefault("refine", True)  # (these tests run every stage; the default skips refinement)
    planner = HybridPlanner(ckpt, HybridConfig(**cfg))
    b = planner.policy.builder
    planner.policy = Policy(StraightNet(b).to(b.model.dtype), b)
    return planner


def test_the_policy_stage_returns_a_verified_rollout(ckpt, h):
    [tr] = scripted(ckpt, n_rollouts=2).plan_many([h.problem(goal_configuration=True)])
    assert tr.extras["stage"] == "policy" and tr.extras["status"] == "ok" and tr.extras["success"]
    assert tr.extras["verified_by"] == "mesh" and tr.planner == "hybrid"
    st = tr.extras["stage_time_s"]
    assert st["policy"] > 0 and st["refine"] == 0 and st["fallback"] == 0
    assert tr.planning_time_s == pytest.approx(sum(st.values()), rel=0.2)


def test_selection_takes_the_first_rollout_that_verifies(ckpt, h):
    """Of two reached rollouts the colliding one is passed over for the free one."""
    from elmp.policy.rollout import RolloutResult

    p = h.problem([h.wall_at((h.Q0 + h.Q1) / 2)])
    planner = scripted(ckpt)
    from elmp.robot.mesh_checker import mesh_checker

    detour = np.concatenate([h.line(h.Q0, h.Q0 + [0, -0.4, 0, 0.3, 0, 0, 0], 10),
                             h.line(h.Q0 + [0, -0.4, 0, 0.3, 0, 0, 0], h.Q1, 12)[1:]])  # fmt: skip
    r = RolloutResult([h.line(h.Q0, h.Q1), detour], np.array([True, True]), np.zeros(2), np.zeros(2), 0.0, 0.0)
    k, tr = planner._select(p, r, mesh_checker())
    if k is None:  # the detour must be free for this test to mean anything
        pytest.fail("the hand-made detour collides; pick another")
    assert k == 1 and tr.extras["status"] == "ok"


def test_refinement_and_fallback_when_the_policy_collides(ckpt, h):
    blocked = h.problem([h.wall_at((h.Q0 + h.Q1) / 2, half=0.05)], goal_configuration=True)
    # (a budget far above its 100 iterations' cost: a loaded machine must not turn this into a fallback)
    [tr] = scripted(ckpt, n_rollouts=1, refine_time_s=120.0, time_limit=240.0).plan_many([blocked])
    assert tr.extras["stage"] == "refine" and tr.extras["status"] == "ok"
    [tr] = scripted(ckpt, n_rollouts=1, refine=False).plan_many([blocked])
    assert tr.extras["stage"] == "fallback" and tr.extras["status"] == "ok"
    assert tr.extras["stage_time_s"]["fallback"] > 0
    [tr] = scripted(ckpt, n_rollouts=1, refine=False, fallback=None).plan_many([blocked])
    assert tr.extras["stage"] is None and tr.extras["status"] == "no_solution" and not tr.extras["success"]
    assert not tr.extras["has_trajectory"]


def test_the_clearance_projection_takes_the_policy_around_a_wall(ckpt, h):
    """The straight-line policy runs into the wall; with the projection (the default) its rollout
    bends around it and verifies, so no later stage is needed."""
    from elmp.policy.config import ClearanceConfig

    blocked = h.problem([h.wall_at((h.Q0 + h.Q1) / 2, half=0.05)], goal_configuration=True)
    [tr] = scripted(ckpt, n_rollouts=1, refine=False, fallback=None, clearance=ClearanceConfig()).plan_many([blocked])
    assert tr.extras["stage"] == "policy" and tr.extras["status"] == "ok" and tr.extras["verified_by"] == "mesh"


def test_none_turns_the_projection_and_homing_off_as_for_the_policy_planner(ckpt):
    from elmp.policy.config import ClearanceConfig, HomingConfig

    assert HybridPlanner(ckpt).cfg.clearance == ClearanceConfig() and HybridPlanner(ckpt).cfg.homing == HomingConfig()
    off = HybridPlanner(ckpt, clearance=None, homing=None)
    assert off.cfg.clearance is None and off.cfg.homing is None


def test_one_infeasible_problem_never_stops_the_others(ckpt, h):
    from elmp.robot.mesh_checker import mesh_checker

    rng = np.random.default_rng(0)
    c = mesh_checker()
    bad_start = next(q for q in rng.uniform(c.robot.lower, c.robot.upper, (500, 7))
                     if c.check(q, h.problem().scene, None).self)  # fmt: skip
    far = {"position": [3.0, 0.0, 0.5], "quaternion": [0, 1, 0, 0]}
    problems = [h.problem(start=bad_start, pid="a"), h.problem(target=far, pid="b"), h.problem(pid="c")]
    out = scripted(ckpt, n_rollouts=2).plan_many(problems)
    assert [t.extras["status"] for t in out] == ["start_invalid", "unreachable_target", "ok"]
    assert [t.problem_id for t in out] == ["a", "b", "c"]


def test_plan_exit_codes_and_the_written_file(ckpt, h, tmp_path, capsys):
    far = {"position": [3.0, 0.0, 0.5], "quaternion": [0, 1, 0, 0]}
    save_problems([h.problem(pid="ok"), h.problem(target=far, pid="far")], str(tmp_path / "p.json"))
    argv = ["plan", "--problems", str(tmp_path / "p.json"), "--planner", "policy", "--checkpoint", ckpt, "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "t.json")]) == 3  # written, one did not succeed
    d = json.loads((tmp_path / "t.json").read_text())
    assert [t["problem_id"] for t in d] == ["ok", "far"] and d[1]["status"] == "unreachable_target"
    assert all(t["verified_by"] == "mesh" and "planner_success" in t for t in d)
    assert d[0]["joint_names"][0] == "panda_joint1" and len(d[0]["time_from_start"]) == len(d[0]["configurations"])
    assert "far: unreachable_target" in capsys.readouterr().out
    # malformed input: exit 2, nothing written
    assert main([*argv, "--out", str(tmp_path / "t2.json"), "--time-limit", "3"]) == 2
    assert not (tmp_path / "t2.json").exists()
    assert main([*argv, "--out", str(tmp_path)]) == 2  # a directory
    # every result ok: exit 0 (the optimizer solves the open problem)
    assert main(["plan", "--problems", str(tmp_path / "p.json"), "--index", "0", "--planner", "optimizer",
                 "--quiet", "--out", str(tmp_path / "t3.json")]) == 0  # fmt: skip


def test_a_goal_near_contact_is_reached_through_a_pre_goal(ckpt, h):
    """A box a few mm beyond the fingertips: the goal is free for the mesh checker but inside the
    planners' 1 cm margin (RRTConnect alone: goal_invalid). Refinement and the fallback plan to a
    pre-goal backed off along the approach axis and finish in a straight line; verified."""
    from elmp.geometry.transforms import matrix_to_quat_np
    from elmp.robot.mesh_checker import mesh_checker
    from elmp.robot.model import robot_model
    from elmp.robot.sphere_checker import SphereChecker

    m = robot_model(torch.float64)
    T = m.tcp(m.frames(torch.as_tensor(h.Q1[None]))).numpy()[0]
    quat = matrix_to_quat_np(T[:3, :3]).tolist()
    c = mesh_checker()
    for gap in np.arange(0.001, 0.02, 0.001):  # the nearest box face the goal is free of
        box = {"type": "box", "name": "surface", "center": (T[:3, 3] + (gap + 0.02) * T[:3, 2]).tolist(),
               "quaternion": quat, "half_extents": [0.06, 0.06, 0.02]}  # fmt: skip
        p = h.problem([box, h.wall_at((h.Q0 + h.Q1) / 2, half=0.05)], goal_configuration=True)
        if not c.check(h.Q1, p.scene, None).env:
            break
    assert not SphereChecker(p.scene, None).valid(h.Q1)  # inside the planners' margin: near contact
    [tr] = scripted(ckpt, n_rollouts=1).plan_many([p])
    assert tr.extras["status"] == "ok" and tr.extras["stage"] == "refine" and tr.extras["near_contact"]
    assert tr.extras["approach"] and np.allclose(tr.configurations[-1], h.Q1)
    [tr] = scripted(ckpt, n_rollouts=1, refine=False).plan_many([p])
    assert tr.extras["status"] == "ok" and tr.extras["stage"] == "fallback" and tr.extras["approach"]
    # RRTConnect alone takes the same way (it refused such goals as goal_invalid)
    from elmp.planning.registry import get_planner
    from elmp.verification.verify import verify

    [tr] = get_planner("rrtconnect").plan_many([p])
    tr, _ = verify(p, tr)
    assert tr.extras["status"] == "ok" and tr.extras["approach"] and np.allclose(tr.configurations[-1], h.Q1)


def test_fallback_runs_again_with_a_new_seed_while_time_is_left(ckpt, h, monkeypatch):
    """A fallback run that finds no path is retried (new seed) within the time limit; a problem
    whose start is invalid is not."""
    from elmp.planning import classical as planners

    seeds = []
    real = planners.OMPLPlanner.plan_many

    def first_fails(self, problems, seed=0, **kw):
        seeds.append(seed)
        if len(seeds) == 1:
            return [planners.no_trajectory(p, self.name, "no_solution", 0.01) for p in problems]
        return real(self, problems, seed=seed, **kw)

    monkeypatch.setattr(planners.OMPLPlanner, "plan_many", first_fails)
    blocked = h.problem([h.wall_at((h.Q0 + h.Q1) / 2, half=0.05)], goal_configuration=True)
    [tr] = scripted(ckpt, n_rollouts=1, refine=False).plan_many([blocked], seed=3)
    assert tr.extras["stage"] == "fallback" and tr.extras["status"] == "ok" and tr.extras["fallback_runs"] == 2
    assert len(seeds) == 2 and seeds[0] != seeds[1]
    seeds.clear()
    monkeypatch.setattr(planners.OMPLPlanner, "plan_many",
                        lambda self, ps, seed=0, **kw: seeds.append(seed) or
                        [planners.no_trajectory(p, self.name, "start_invalid", 0.01) for p in ps])  # fmt: skip
    [tr] = scripted(ckpt, n_rollouts=1, refine=False).plan_many([blocked], seed=3)
    assert len(seeds) == 1 and not tr.extras["success"]


@pytest.mark.parametrize("kw, field", [({"n_rollouts": 0}, "n_rollouts"), ({"n_rollouts": 2.5}, "n_rollouts"),
                                       ({"time_limit": float("nan")}, "time_limit"),
                                       ({"fallback": "rrt*"}, "fallback"), ({"stall_steps": -1}, "stall_steps"),
                                       ({"stall_rad": 0.0}, "stall_rad")])  # fmt: skip
def test_bad_hybrid_config_names_the_field(kw, field):
    from elmp.errors import InputError

    with pytest.raises(InputError) as e:
        HybridConfig(**kw)
    assert e.value.field == field
