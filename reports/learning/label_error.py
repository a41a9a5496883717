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


def steps(policy, L: Labels, bank: dict, chunk: int = 4096) -> np.ndarray:
    """Δq of ``policy`` at every labelled state of ``L`` (N, dof), the problems' statics from ``bank``."""
    out = []
    for a in range(0, len(L), chunk):
        sl = slice(a, a + chunk)
        q = torch.as_tensor(L.states[sl], dtype=torch.float32)
        uniq, rows = torch.unique(torch.as_tensor(L.problem[sl]), return_inverse=True)
        with torch.no_grad():
            d = policy.step(q, policy.model.frames(q), policy.context({k: v[uniq] for k, v in bank.items()}), rows)
        out.append(d.numpy())
    return np.concatenate(out)


def step_errors(policy, L: Labels, bank: dict) -> np.ndarray:
    """``‖q + Δq_net(q) − label‖²`` at every labelled state of ``L``."""
    return np.square(L.states + steps(policy, L, bank) - L.labels).sum(-1)


def report(policy, L: Labels, e: np.ndarray) -> dict:
    """``e`` the step errors of ``policy`` at ``L``'s states -> the mean error on the non-corrective
    states (``rest``, rad²) and ``error / correction`` on the corrective ones near the target
    (``homing``) and elsewhere (``projection``), with their counts and mean corrections."""
    corr = L.corrective()
    nxt = np.vstack([L.states[1:], L.states[-1:]])
    size = np.square(L.labels - nxt).sum(-1)  # the correction: the label against the student's own next state
    tgt = np.array([L.problems[k].target.position for k in L.problem])
    with torch.no_grad():
        frames = policy.model.frames(torch.as_tensor(L.states, dtype=torch.float32))
        tcp = policy.model.tcp(frames)[:, :3, 3].numpy()
    near = np.linalg.norm(tcp - tgt, axis=1) < DEFAULT_HOMING.radius + 0.01
    out = {"states": len(L), "corrective": float(corr.mean()), "rest": float(e[~corr].mean())}
    for name, sel in (("homing", corr & near), ("projection", corr & ~near)):
        out[name] = float(e[sel].mean() / size[sel].mean()) if sel.any() else float("nan")
        out[f"{name}_n"], out[f"{name}_correction"] = int(sel.sum()), float(size[sel].mean()) if sel.any() else 0.0
        out[f"{name}_error"] = float(e[sel].mean()) if sel.any() else 0.0
    return out


def main(path: str, checkpoints: list[str]) -> None:
    torch.set_num_threads(1)
    L = Labels([path])
    for ck in checkpoints:
        p = load_policy(ck)
        r = report(p, L, step_errors(p, L, L.bank(p.builder)))
        print(f"{ck}: {r['states']} states, corrective {r['corrective']:.1%}; error on the rest {r['rest']:.2e} rad²")
        for name, label in (("homing", "near the target (homing)"), ("projection", "elsewhere (projection)")):
            print(f"  {label:26s} {r[name + '_n']:6d} states: correction {r[name + '_correction']:.2e}, error "
                  f"{r[name + '_error']:.2e} rad² (error / correction {r[name]:.2f})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
