"""Start-up cost of the CLI: `elmp --help` and `elmp problems --n 1`, beside a bare `python -c pass`
and `python -c "import torch"` measured in the same run (medians of --repeats runs; ratios are the
point, the machine is noisy). `problems` runs twice: with the cache of derived robot data
(`$ELMP_CACHE`: parsed URDF, hulls, self-collision pairs, sphere fits) warm, as every run after
the first, and with an empty cache per run (the default Panda's hulls, spheres and self pairs then
come from the package, ``elmp/derived``), and once more with numba's compiled-code cache empty
too: the very first run after an install.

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
    base = None
    for name, cmd in rows.items():
        cold = name.startswith("  ...")
        t = median_s(cmd, 1 if cold else args.repeats, cold_cache=cold, cold_numba="compiled" in name)
        base = base or t
        print(f"{name:28s} {t:7.2f} s   ({t / base:5.1f}x python -c pass)")


if __name__ == "__main__":
    main()
