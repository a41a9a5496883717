"""A checkpoint with some of its network's weightless options changed (e.g. ``lookahead_steps``):
``python reports/learning/with_options.py IN.pt OUT.pt KEY=VALUE ...``. The state must load into
the network the new options build as it is (strict), else it refuses: only sizes that hold no
weights may change. For probes (evaluating a trained network with another look-ahead count)."""

import sys

import torch

from elmp.policy.checkpoint import load_checkpoint, load_policy
from elmp.policy.config import NetworkConfig, override_network
from elmp.policy.networks import build_network


def main(src: str, out: str, *pairs: str) -> None:
    ck = load_checkpoint(src)
    cfg = override_network(NetworkConfig.from_dict(ck["network"]), pairs)
    builder = load_policy(src).builder
    net = build_network(cfg, builder)
    net.load_state_dict(ck["model"])  # (strict: a weightless change only)
    ck = {k: v for k, v in ck.items() if k != "optimizer"}
    torch.save({**ck, "network": cfg.to_dict()}, out)
    print(f"wrote {out}: {', '.join(pairs)}")


if __name__ == "__main__":
    main(*sys.argv[1:])
