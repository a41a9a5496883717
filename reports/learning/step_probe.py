"""The network alone with its steps made finer: each Δq scaled by S (``scale S``) or capped so that
no joint moves more than C rad (``cap C``), with more steps allowed — does the network fail by its
step size (a coarse integration of a field that avoids obstacles) or by its field?

    python reports/learning/step_probe.py scale 0.5 300 OUT [CKPT]    # OUT.json, OUT.records.jsonl
    python reports/learning/step_probe.py cap 0.05 300 OUT [CKPT]

On the 100 selection problems (``runs/sel100.json``), the continuous verifier; a probe, not a
planner option: it patches the policy step in this process only."""

import sys

import numpy as np

from elmp.policy import step as stepmod


def patched(mode: str, value: float):
    orig = stepmod.PolicyStep.__call__

    def call(self, q, delta, dist, rows=None):
        if mode == "scale":
            delta = delta * value
        elif isinstance(delta, np.ndarray):
            delta = delta * np.minimum(1.0, value / np.maximum(np.abs(delta).max(axis=1, keepdims=True), 1e-9))
        else:
            delta = delta * (value / delta.abs().amax(1, keepdim=True).clamp_min(1e-9)).clamp(max=1.0)
        return orig(self, q, delta, dist, rows)

    return call


def main(mode: str, value: float, steps: int, out: str, ckpt: str | None = None) -> None:
    from elmp.evaluation.runner import evaluate, metrics_document, write_metrics, write_records
    from elmp.planning.registry import get_planner
    from elmp.problems.io import load_problems

    if mode not in ("scale", "cap"):
        sys.exit("mode: scale or cap")
    stepmod.PolicyStep.__call__ = patched(mode, value)
    ps = load_problems("runs/sel100.json").problems
    ev = evaluate(ps, get_planner("network", ckpt, batch_size=20, max_steps=steps, threads=1))
    doc = metrics_document(ev, problems_path="runs/sel100.json")
    write_records(out + ".records.jsonl", ev.records)
    write_metrics(out + ".json", doc)
    print(f"{mode} {value} ({steps} steps): success {doc['success_rate']:.0%}, env collision "
          f"{doc['env_collision_rate']:.0%}, within 1 cm {doc['position_within_1cm']:.0%}")  # fmt: skip


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], float(a[1]), int(a[2]), a[3], a[4] if len(a) > 4 else None)
