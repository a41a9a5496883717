"""How much of a student's step its Jacobian head makes, on a labels file.

    python reports/learning/head_share.py LABELS.h5 CKPT [CKPT ...]

For each checkpoint with a Jacobian head (``--network jacobian_head=true``): the size ``‖Δq‖`` of
the whole step and of the head's part (the step minus the same step with the head's last layer
at zero), on every labelled state, the corrective ones (where the teacher stepped in) apart, beside
the size of the teacher's correction there (``‖label − the student's own next state‖``). A head
that does the projection's work has a part of the correction's size on the corrective states."""

import sys

import numpy as np
import torch
from label_error import steps  # (beside this script)

from elmp.policy.checkpoint import load_policy
from elmp.training.distill import Labels


def main(path: str, checkpoints: list[str]) -> None:
    torch.set_num_threads(1)
    L = Labels([path])
    corr = L.corrective()
    nxt = np.vstack([L.states[1:], L.states[-1:]])
    size = np.linalg.norm(L.labels - nxt, axis=1)
    print(f"{path}: {len(L)} states, {corr.sum()} corrective; the correction there: mean {size[corr].mean():.4f} rad")
    for ck in checkpoints:
        p = load_policy(ck)
        net = p.net
        if not net.opts.jacobian_head:
            print(f"{ck}: no Jacobian head")
            continue
        bank = L.bank(p.builder)
        full = steps(p, L, bank)
        last = net.push if net.opts.push_hidden == 0 else net.push[-1]
        with torch.no_grad():
            saved = last.weight.clone(), last.bias.clone()
            last.weight.zero_(), last.bias.zero_()
        try:
            head = np.linalg.norm(full - steps(p, L, bank), axis=1)
        finally:
            with torch.no_grad():
                last.weight.copy_(saved[0]), last.bias.copy_(saved[1])
        whole = np.linalg.norm(full, axis=1)
        print(f"{ck}: step {whole.mean():.4f} rad; the head's part: {head[~corr].mean():.4f} elsewhere, "
              f"{head[corr].mean():.4f} on the corrective states (p90 {np.percentile(head[corr], 90):.4f})")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
