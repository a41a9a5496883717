"""How far one optimiser step on the Jacobian head moves the action, against one on the decoder.

    python reports/learning/push_step_size.py CKPT

``CKPT`` a ``local`` network without the head (the round-6 student: ``git show
76c3e8f:src/elmp/checkpoints/elmp-cpu.pt``). For the head as a linear push (scale 1) and as an MLP
push of width 64 at scales 1, 0.1, 0.03 — each widened onto the checkpoint at zero —, and for the
decoder's last layer: the mean change of Δq on 8 problems' start states after one sign step of
1e-3 on every weight of that part (Adam's first step has this size), along a random direction."""

import sys

import numpy as np
import torch

from elmp.policy.checkpoint import load_checkpoint, load_policy
from elmp.policy.config import NetworkConfig
from elmp.policy.local import widen_state
from elmp.policy.networks import build_network
from elmp.policy.observation import stack_statics
from elmp.problems.sampling import sample_problems


def main(path: str) -> None:
    torch.manual_seed(0)
    torch.set_num_threads(1)
    pol, ck = load_policy(path), load_checkpoint(path)
    probs = sample_problems("cubby", 4, seed=3) + sample_problems("dresser", 4, seed=4)
    rows = [pol.builder.statics(p, np.random.default_rng(i)) for i, p in enumerate(probs)]
    q = torch.as_tensor(np.stack([p.start for p in probs]), dtype=torch.float32)
    F = pol.model.frames(q)
    for P, scale in [(0, 1.0), (64, 1.0), (64, 0.1), (64, 0.03)]:
        opts = {"jacobian_head": True} if P == 0 else {"jacobian_head": True, "push_hidden": P, "push_scale": scale}
        net = build_network(NetworkConfig.from_dict(ck["network"]).with_options(**opts), pol.builder)
        net.load_state_dict(widen_state(ck["model"], net))
        pol.net = net
        with torch.no_grad():
            ctx = pol.context(stack_statics(rows))
            base = pol.step(q, F, ctx)
        for part, mod in (("head", net.push), ("decoder's last layer", net.decoder[-1])):
            saved = [p.detach().clone() for p in mod.parameters()]
            net.zero_grad()
            (pol.step(q, F, ctx) * torch.randn(q.shape)).sum().backward()
            with torch.no_grad():
                for p in mod.parameters():
                    p += 1e-3 * torch.sign(p.grad)
                moved = (pol.step(q, F, ctx) - base).norm(dim=1).mean().item()
                for p, s in zip(mod.parameters(), saved):
                    p.copy_(s)
            head = "linear" if P == 0 else f"MLP {P}"
            print(f"push {head:7s} x {scale:<5} one step on the {part}: the action moves {moved:.4f} rad")
    print(f"(the step itself: {base.norm(dim=1).mean().item():.4f} rad)")


if __name__ == "__main__":
    main(sys.argv[1])
