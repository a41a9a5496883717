"""Does the student see what its teacher sees? The same student states labelled twice: by the
policy whose projection keeps clear of the dense 16,384-point cloud (the default teacher) and by
the same policy on the network's own observation cloud (``cloud_points`` 0).

    python reports/learning/obs_cloud.py CKPT OUTDIR [N]     # N problems (default 64), seed 45000

Prints, on the dense teacher's corrective states, the power of the difference of the two
corrections over the dense correction's (two samples of the dense cloud differ by 0.15:
``cloud_noise.py``), the ratio of their powers and their cosine."""

import dataclasses
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from cloud_noise import corrections  # noqa: E402


def main(ckpt: str, out: str, n: int = 64) -> None:
    from elmp.planning.policy import DEFAULT_CLEARANCE
    from elmp.training.distill import LabelConfig, make_labels

    os.makedirs(out, exist_ok=True)
    base = dataclasses.asdict(DEFAULT_CLEARANCE)
    paths = {}
    for name, pts in (("dense", base["cloud_points"]), ("obs", 0)):
        paths[name] = p = os.path.join(out, f"labels-{name}.h5")
        if not os.path.exists(p):
            make_labels(LabelConfig(out=p, checkpoint=ckpt, n=n, seed=45000, threads=1, progress=False,
                                    clearance={**base, "cloud_points": pts}))  # fmt: skip
    (Sa, ca), (Sb, cb) = corrections(paths["dense"]), corrections(paths["obs"])
    assert np.array_equal(Sa, Sb), "the two runs visited different states"
    na, nb = np.square(ca).sum(1), np.square(cb).sum(1)
    corr = na > 1e-4
    d = np.square(ca - cb).sum(1)
    cos = (ca[corr] * cb[corr]).sum(1) / np.sqrt(na[corr] * nb[corr] + 1e-12)
    print(f"{len(Sa)} states; the dense teacher corrects {corr.sum()}, the observation-cloud one {(nb > 1e-4).sum()}")
    diff, power = d[corr].mean() / na[corr].mean(), nb[corr].mean() / na[corr].mean()
    print(f"on the dense teacher's corrective states: |obs - dense|^2 / |dense|^2 = {diff:.2f}, "
          f"|obs|^2 / |dense|^2 = {power:.2f}, cosine median {np.median(cos):.2f}")  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 64)
