"""Can a network fit the teacher's corrections at all? Train on a few problems' labels only and watch
``error / correction`` on those same states (``label_error.py``'s measure) fall — or not.

    python reports/learning/fit_labels.py LABELS.h5 [LABELS.h5 ...] --problems 64 --steps 1500 \
        [--init CKPT | --scratch CKPT --network decoder=1024,512,512 ...] [--lr 1e-3] [--lambda-fk 1] \
        [--lambda-action 1] [--batch 512] [--every 250] [--seed 0] [--save OUT.pt]

The label term of ``train-bc`` (``bc_loss`` with the label as the next waypoint; the same batches of
32 states from each of 16 problems), with nothing else: no expert data, no validation rollouts, so
a few minutes on two cores answer whether the corrections are representable (the training
error falls towards 0) before hours of BC are spent. ``--init``: start from a checkpoint's
weights; ``--scratch``: a fresh network of that checkpoint's sizes (and observation, action
scale), changed by ``--network KEY=VALUE``."""

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
from label_error import report, step_errors  # noqa: E402

from elmp.policy.checkpoint import Checkpoint, load_checkpoint  # noqa: E402
from elmp.policy.config import NetworkConfig, override_network  # noqa: E402
from elmp.policy.networks import Policy, build_network  # noqa: E402
from elmp.training.distill import Labels  # noqa: E402
from elmp.training.losses import bc_loss  # noqa: E402


def subset(L: Labels, n: int) -> Labels:
    """The states of the first ``n`` problems with any (whole runs kept: ``corrective`` stays right)."""
    keep = np.isin(L.problem, np.unique(L.problem)[:n])
    for name in ("states", "labels", "problem", "step"):
        setattr(L, name, getattr(L, name)[keep])
    return L


def make_policy(args) -> Policy:
    ck = load_checkpoint(args.init or args.scratch)
    policy = Checkpoint.from_dict(ck).policy("cpu")
    if args.scratch:
        cfg = override_network(NetworkConfig.from_dict(ck["network"]), args.network)
        torch.manual_seed(args.seed)
        net = build_network(cfg, policy.builder)
        net.action_scale.copy_(policy.net.action_scale)
        policy = Policy(net, policy.builder)
    policy.net.train()
    return policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("labels", nargs="+")
    ap.add_argument("--problems", type=int, default=64)
    ap.add_argument("--steps", type=int, default=1500)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--init")
    g.add_argument("--scratch")
    ap.add_argument("--network", nargs="*", default=[])
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--lambda-action", type=float, default=1.0)
    ap.add_argument("--lambda-fk", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--every", type=int, default=250)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--save")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    L = subset(Labels(args.labels), args.problems)
    policy = make_policy(args)
    net, model = policy.net, policy.model
    lab = L.tensors(policy.builder, "cpu")
    n_par = sum(p.numel() for p in net.parameters())
    print(f"{len(L)} states of {args.problems} problems; {n_par:,} parameters; lr {args.lr}, "
          f"λ_action {args.lambda_action}, λ_fk {args.lambda_fk}", flush=True)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    t0 = time.perf_counter()

    def evaluate(step: int) -> None:
        net.eval()
        r = report(policy, L, step_errors(policy, L, lab.bank))
        net.train()
        print(f"step {step:5d} ({time.perf_counter() - t0:6.0f} s): rest {r['rest']:.2e} rad²; homing "
              f"{r['homing']:.2f}, projection {r['projection']:.2f} (error / correction)", flush=True)

    evaluate(0)
    for step in range(1, args.steps + 1):
        j = lab.batch(args.batch, args.seed, step)
        uniq, rows = torch.unique(lab.problem[j], return_inverse=True)
        q, y = lab.q[j], lab.y[j]
        ctx = policy.context({k: v[uniq] for k, v in lab.bank.items()})
        delta = policy.step(q, model.frames(q), ctx, rows)
        loss = bc_loss(model, q, delta, y, lab.bank["tool_spheres"][uniq][rows], args.lambda_action,
                       args.lambda_fk)["loss"]  # fmt: skip
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        if step % args.every == 0 or step == args.steps:
            evaluate(step)
    if args.save:
        torch.save(net.state_dict(), args.save)


if __name__ == "__main__":
    main()
