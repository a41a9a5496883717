"""Policy networks: shapes, gradient flow to every parameter, golden outputs, sizes."""

import dataclasses
import json
import os
from pathlib import Path

import pytest
import torch

from elmp.policy.networks import POINTNET_KINDS, NetworkConfig, PolicyNet, count_parameters, flops_per_step
from elmp.policy.presets import get_preset

GOLDEN = Path(__file__).parents[1] / "fixtures" / "golden_policy.json"


def synthetic_obs(segments, B=3, seed=0, dtype=torch.float64):
    """A fixed-seed observation independent of the robot model and the samplers."""
    g = torch.Generator().manual_seed(seed)
    n = sum(segments)
    xyz = torch.rand(B, n, 3, generator=g, dtype=dtype) * torch.tensor([1.2, 1.6, 1.0], dtype=dtype)
    xyz -= torch.tensor([0.0, 0.8, 0.0], dtype=dtype)
    cls = torch.cat([torch.full((s,), float(c), dtype=dtype) for c, s in enumerate(segments)])
    return {
        "points": torch.cat([xyz, cls.expand(B, -1)[..., None]], -1),
        "q_norm": torch.rand(B, 7, generator=g, dtype=dtype) * 2 - 1,
        "pose": torch.rand(B, 12, generator=g, dtype=dtype),
        "tool_box": torch.rand(B, 7, generator=g, dtype=dtype),
    }


def cpu_net(kind, seed=0, dtype=torch.float64):
    p = get_preset("cpu")
    o = p.observation
    segments = (o.n_robot, o.n_scene, o.n_target)
    torch.manual_seed(seed)
    return PolicyNet(p.network(kind), segments).to(dtype), segments


@pytest.mark.parametrize("kind", POINTNET_KINDS)
def test_forward_and_gradient_reaches_every_parameter(kind):
    net, seg = cpu_net(kind)
    obs = synthetic_obs(seg)
    obs["points"].requires_grad_(True)
    out = net(obs)
    assert out.shape == (3, 7) and torch.isfinite(out).all()
    out.square().sum().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, f"no gradient reaches {name}"
    assert obs["points"].grad[..., :3].abs().sum() > 0  # APG needs d(out)/d(points)


def test_kinds_differ_in_what_they_read():
    seg_obs = None
    for kind in POINTNET_KINDS:
        net, seg = cpu_net(kind)
        seg_obs = seg_obs or synthetic_obs(seg)
        a = net(seg_obs)
        changed = dict(seg_obs, pose=seg_obs["pose"] + 1.0)
        moved_pose = not torch.allclose(a, net(changed))
        changed = dict(seg_obs, tool_box=seg_obs["tool_box"] + 1.0)
        moved_box = not torch.allclose(a, net(changed))
        assert moved_pose == (kind in ("elmp", "bbox"))  # MπNets-style: the target only as points
        assert moved_box == (kind == "bbox")


def _golden_values():
    out = {}
    for kind in POINTNET_KINDS:
        net, seg = cpu_net(kind, seed=123)
        with torch.no_grad():
            out[kind] = net(synthetic_obs(seg, seed=7)).tolist()
    return out


def test_golden_outputs():
    """A fixed-seed input through each network at a fixed-seed init equals the stored outputs:
    a silent change of an op (ball query order, grouping, norm, init) fails here.
    Regenerate deliberately with ELMP_REGEN_GOLDEN=1 and say why in the commit."""
    values = _golden_values()
    if os.environ.get("ELMP_REGEN_GOLDEN") == "1":
        GOLDEN.write_text(json.dumps({"torch": torch.__version__, "outputs": values}, indent=1) + "\n")
    stored = json.loads(GOLDEN.read_text())["outputs"]
    for kind in POINTNET_KINDS:
        torch.testing.assert_close(torch.tensor(values[kind]), torch.tensor(stored[kind]), rtol=1e-6, atol=1e-9)


def test_sizes_match_the_spec():
    paper = get_preset("paper").network("elmp")
    f = flops_per_step(paper)
    assert 3.0e9 < f["total"] < 3.5e9  # SPEC §8: a paper-size PointNet++ forward is ~3.3 GFLOP
    cpu = flops_per_step(get_preset("cpu").network("elmp"))["total"]
    assert f["total"] / cpu > 30
    o = get_preset("paper").observation
    net = PolicyNet(paper, (o.n_robot, o.n_scene, o.n_target))
    assert len(net.centres1) == 512 and len(net.centres2) == 128
    assert 15e6 < count_parameters(net) < 25e6


def test_config_round_trip():
    cfg = get_preset("cpu").network("bbox")
    assert NetworkConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


class _ToyNet(torch.nn.Module):
    """A network kind that exists only in this test: registered with one line, built by the house."""

    @classmethod
    def build(cls, cfg, builder):
        return cls(cfg)

    def __init__(self, cfg):
        super().__init__()
        self.cfg = cfg
        self.lin = torch.nn.Linear(cfg.dof, cfg.dof)


@dataclasses.dataclass(frozen=True)
class _ToyOptions:
    width: int = 8


def test_a_new_network_kind_is_one_registry_line(monkeypatch):
    from elmp.policy import config, networks
    from elmp.policy.config import NetworkKind

    monkeypatch.setitem(config.NETWORK_KINDS, "toy", NetworkKind("toy", __name__, "_ToyNet"))
    net = networks.build_network(NetworkConfig(kind="toy"), builder=None)
    assert isinstance(net, _ToyNet) and net.cfg.kind == "toy" and net.cfg.options is None
    from elmp.policy.presets import get_preset

    assert get_preset("tiny").network("toy").options is None  # a preset serves a kind without options too
    assert not networks.Policy(net, None).local  # a forward kind, as its entry says
    # a kind with sizes of its own: its options dataclass beside its network, named by its entry
    monkeypatch.setitem(config.NETWORK_KINDS, "toy", NetworkKind("toy", __name__, "_ToyNet", options=_ToyOptions))
    cfg = NetworkConfig(kind="toy").with_options(width=3)
    assert cfg.options == _ToyOptions(3) and NetworkConfig.from_dict(cfg.to_dict()) == cfg
    assert isinstance(networks.build_network(cfg, builder=None), _ToyNet)


def test_every_registered_kind_names_its_class_and_unknown_kinds_are_refused():
    import importlib

    from elmp.errors import InputError
    from elmp.policy.config import NETWORK_KINDS, network_kind

    for kind in NETWORK_KINDS.values():
        assert hasattr(getattr(importlib.import_module(kind.module), kind.cls), "build")
    assert network_kind("local").context and not network_kind("bbox").tool_points
    with pytest.raises(InputError, match="unknown network kind 'nope'"):
        network_kind("nope")


def test_the_compiled_step_agrees_with_the_eager_one_and_leaves_training_eager():
    """compile_policy: rollouts without gradient run compiled kernels and agree with the eager step
    to float rounding; a step with gradient still runs (and differentiates) the eager code."""
    from dataclasses import replace

    import numpy as np

    from elmp.policy.checkpoint import fresh_checkpoint, load_policy
    from elmp.policy.networks import compile_policy
    from elmp.policy.rollout import rollout
    from elmp.problems.sampling import sample_problems

    tiny = get_preset("tiny")
    ck = fresh_checkpoint(replace(tiny.network("local"), goal_q=True), tiny.observation, seed=2)
    eager, fast = load_policy(ck), load_policy(ck)
    compile_policy(fast.net, fast.builder)
    problems = sample_problems("tabletop", 1, seed=4)
    a = rollout(eager.net, eager.builder, problems, max_steps=4, seed=1)
    b = rollout(fast.net, fast.builder, problems, max_steps=4, seed=1)
    from elmp.policy import networks

    assert fast.net in networks._COMPILED and eager.net not in networks._COMPILED
    import copy

    assert copy.deepcopy(fast.net) not in networks._COMPILED  # (a copy runs its own weights, eagerly)
    np.testing.assert_allclose(a.configurations[0], b.configurations[0], atol=1e-5, rtol=0)
    q = torch.as_tensor(np.asarray(problems[0].start)[None], dtype=torch.float32).requires_grad_(True)
    frames = fast.model.frames(q)  # with gradient: the eager FK
    assert frames.requires_grad
