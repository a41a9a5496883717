"""How much of the teacher's projection correction is the sample of its cloud: the same student
states labelled twice, with two samples of the dense cloud the projection keeps clear of.

    python reports/learning/cloud_noise.py CKPT OUTDIR [--n 64] [--seed 45000]

``elmp teacher-labels`` twice on the same problems and observation seeds; the second run draws
the projection's clouds from another random stream (``elmp.policy.clearance.CLOUD_STREAM``), so
the student's rollout — and so every labelled state — is the same and only the cloud differs.
Prints, on the states either run corrected, the mean squared correction and the mean squared
difference of the two corrections: half of that over the correction is the share of the
correction's power that no student can learn from its own (differently sampled) observation."""

import argparse
import os
import sys

import h5py
import numpy as np


def label(ckpt: str, out: str, n: int, seed: int, stream: int) -> None:
    import elmp.policy.clearance as clearance
    from elmp.cli import main

    clearance.CLOUD_STREAM = stream  # (read where each cloud is drawn)
    rc = main(["teacher-labels", "--checkpoint", ckpt, "--n", str(n), "--seed", str(seed), "--threads", "1",
               "--out", out, "--quiet"])  # fmt: skip
    if rc:
        sys.exit(rc)


def corrections(path: str) -> tuple[np.ndarray, np.ndarray]:
    """The states and the teacher's corrections (label − the student's own next state) of a file,
    for every state whose next state is in it."""
    with h5py.File(path, "r") as f:
        S, L, P, T = f["states"][:], f["labels"][:], f["problem"][:], f["step"][:]
    nxt = np.full_like(S, np.nan)
    same = (P[1:] == P[:-1]) & (T[1:] == T[:-1] + 1)
    nxt[:-1][same] = S[1:][same]
    ok = ~np.isnan(nxt[:, 0])
    return S[ok], (L - nxt)[ok]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint"), ap.add_argument("out")
    ap.add_argument("--n", type=int, default=64), ap.add_argument("--seed", type=int, default=45000)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    import elmp.policy.clearance as clearance

    streams = (clearance.CLOUD_STREAM, clearance.CLOUD_STREAM + 1)
    paths = [os.path.join(a.out, f"labels-stream{s}.h5") for s in streams]
    for s, p in zip(streams, paths):
        if not os.path.exists(p):
            label(a.checkpoint, p, a.n, a.seed, s)
    (Sa, ca), (Sb, cb) = corrections(paths[0]), corrections(paths[1])
    assert np.array_equal(Sa, Sb), "the two runs visited different states"
    na, nb = np.square(ca).sum(1), np.square(cb).sum(1)
    corr = (na > 1e-4) | (nb > 1e-4)
    d = np.square(ca - cb).sum(1)
    power = 0.5 * (na[corr].mean() + nb[corr].mean())
    print(f"{len(Sa)} states, {corr.sum()} corrected by either cloud ({((na > 1e-4) & (nb > 1e-4)).sum()} by both)")
    print(f"mean squared correction {power:.3e} rad², mean squared difference of the two {d[corr].mean():.3e} rad²")
    print(f"the cloud sample's share of the correction's power: {d[corr].mean() / 2 / power:.2f}")


if __name__ == "__main__":
    main()
