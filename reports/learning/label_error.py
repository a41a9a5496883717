"""How much of the teacher's corrections a student has learned, on a labels file it was not trained on.

    python reports/learning/label_error.py LABELS.h5 CKPT [CKPT ...]

For each checkpoint: the squared joint error ``‖q + Δq_net(q) − label‖²`` of the network's step at
every labelled state, split into the corrective states (where the teacher — homing or the
clearance projection — stepped in: the label is not the student's own next state) and the rest;
the corrective states split again by where they lie: within 1 cm beyond the homing radius of the
target (homing) or farther (the projection). ``error / correction`` near 1 means the network
steps as if the teacher had not corrected it; 0, that it steps to the label."""

import sys

import numpy as np
import torch

from elmp.planning.policy import DEFAULT_HOMING
from elmp.policy.checkpoint import load_policy
from elmp.training.distill import Labels


def step_errors(policy, L: Labels, bank: dict, chunk: int = 4096) -> np.ndarray:
    out = []
    for a in range(0, len(L), chunk):
        sl = slice(a, a + chunk)
        q = torch.as_tensor(L.states[sl], dtype=torch.float32)
        uniq, rows = torch.unique(torch.as_tensor(L.problem[sl]), return_inverse=True)
        with torch.no_grad():
            d = policy.step(q, policy.model.frames(q), policy.context({k: v[uniq] for k, v in bank.items()}), rows)
        out.append((q + d - torch.as_tensor(L.labels[sl], dtype=torch.float32)).square().sum(-1).numpy())
    return np.concatenate(out)


def main(path: str, checkpoints: list[str]) -> None:
    torch.set_num_threads(1)
    L = Labels([path])
    corr = L.corrective()
    nxt = np.vstack([L.states[1:], L.states[-1:]])
    size = np.square(L.labels - nxt).sum(-1)  # the correction: the label against the student's own next state
    tgt = np.array([L.problems[k].target.position for k in L.problem])
    for ck in checkpoints:
        p = load_policy(ck)
        e = step_errors(p, L, L.bank(p.builder))
        tcp = p.model.tcp(p.model.frames(torch.as_tensor(L.states, dtype=torch.float32)))[:, :3, 3].numpy()
        near = np.linalg.norm(tcp - tgt, axis=1) < DEFAULT_HOMING.radius + 0.01
        print(f"{ck}: {len(L)} states, corrective {corr.mean():.1%}; error on the rest {e[~corr].mean():.2e} rad²")
        for name, sel in (("near the target (homing)", corr & near), ("elsewhere (projection)", corr & ~near)):
            print(f"  {name:26s} {sel.sum():6d} states: correction {size[sel].mean():.2e}, error {e[sel].mean():.2e}"
                  f" rad² (error / correction {e[sel].mean() / size[sel].mean():.2f})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
