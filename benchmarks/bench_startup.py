"""Start-up cost of the CLI: `elmp --help`, `elmp problems --n 1` and `elmp plan` of one problem
(the hybrid with the shipped model, from a cold process), beside a bare `python -c pass` and
`python -c "import torch"` measured in the same run (medians of --repeats runs; ratios are the
point, the machine is noisy); and `elmp.plan`'s first and second call in one process (the first
pays the imports and numba's cached kernels, the second is warm). `problems` runs twice: with the
cache of derived robot data (`$ELMP_CACHE`: parsed URDF, hulls, self-collision pairs, sphere fits)
warm, as every run after the first, and with an empty cache per run (the default Panda's hulls,
spheres and self pairs then come from the package, ``elmp/derived``), and once more with numba's
compiled-code cache empty too: the very first run after an install.

    python benchmarks/bench_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time


def median_s(cmd: list[str], repeats: int, cold_cache: bool = False, cold_numba: bool = False) -> float:
    ts = []
    for _ in range(repeats):
        env = dict(os.environ, ELMP_CACHE=tempfile.mkdtemp()) if cold_cache else None
        if cold_numba:
            env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp()
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, env=env)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    elmp = [sys.executable, "-m", "elmp.cli"]
    out = os.path.join(tempfile.mkdtemp(), "p.json")
    rows = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "python -c 'import torch'": [sys.executable, "-c", "import torch"],
        "elmp --help": [*elmp, "--help"],
        "elmp problems --n 1": [*elmp, "problems", "--env", "cubby", "--n", "1", "--seed", "1", "--out", out],
        "  ... with an empty cache": [*elmp, "problems", "--env", "cubby", "--n", "1", "--seed", "1", "--out", out],
        "  ... and no compiled code": [*elmp, "problems", "--env", "cubby", "--n", "1", "--seed", "1", "--out", out],
    }
    subprocess.run(rows["elmp problems --n 1"], check=True, capture_output=True)  # fills the cache
    plan_out = os.path.join(tempfile.mkdtemp(), "t.json")
    rows = {**dict(list(rows.items())[:4]), "elmp plan (one problem)": [*elmp, "plan", "--problems", out, "--out",
            plan_out], **dict(list(rows.items())[4:])}  # fmt: skip
    base = None
    for name, cmd in rows.items():
        cold = name.startswith("  ...")
        t = median_s(cmd, 1 if cold else args.repeats, cold_cache=cold, cold_numba="compiled" in name)
        base = base or t
        print(f"{name:28s} {t:7.2f} s   ({t / base:5.1f}x python -c pass)")
    code = ("import time; t0 = time.perf_counter(); import elmp; from elmp.problems.io import load_problems; "
            f"p = list(load_problems({out!r}))[0]; t1 = time.perf_counter(); elmp.plan(p); t2 = time.perf_counter(); "
            "elmp.plan(p, seed=1); t3 = time.perf_counter(); import sys; "
            "print(t1 - t0, t2 - t1, t3 - t2, 'torch' in sys.modules)")  # fmt: skip
    runs = [subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split()
            for _ in range(args.repeats)]  # fmt: skip
    imp, first, second = (statistics.median(float(r[i]) for r in runs) for i in range(3))
    print(
        f"import elmp {imp:.2f} s, then elmp.plan first call {first:.2f} s, second {second * 1e3:.0f} ms "
        f"(torch imported: {runs[0][3]})"
    )


if __name__ == "__main__":
    main()
