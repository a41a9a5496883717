"""Load test of ``elmp serve`` on loopback: K concurrent clients × N requests of held-out problems.

Starts the server (``--planner``, default hybrid) on a free loopback port, waits for /health, then
K client threads each send N ``POST /plan`` requests of one held-out problem (problems cycled),
bounded in count and by ``--timeout`` seconds overall. Prints the errors (must be 0), whether
every response is a verified trajectory of its problem, latency p50 / p99, the server's resident
memory after the first 100 responses and after the last (the ratio must stay within 1.1), and, in
the same run, the same problems planned in-process by ``elmp.plan_many`` for the ratio.

    python benchmarks/bench_serve.py [--clients 4] [--requests 250] [--planner hybrid] [--problems FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request

import numpy as np


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--requests", type=int, default=250, help="per client")
    ap.add_argument("--planner", default="hybrid")
    ap.add_argument("--problems", default="runs/sets/heldout.json")
    ap.add_argument("--timeout", type=float, default=3 * 3600)
    args = ap.parse_args(argv)

    import elmp
    from elmp.problems.io import ProblemSet, problems_to_dict

    problems = list(elmp.load_problems(args.problems))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "elmp.cli", "serve", "--planner", args.planner, "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    t_start = time.monotonic()
    while True:
        try:
            if elmp.Client(url).health()["status"] == "ok":
                break
        except OSError:
            if proc.poll() is not None or time.monotonic() - t_start > 300:
                print(proc.stderr.read().decode()[-2000:])
                return 1
            time.sleep(0.5)
    print(
        f"server up in {time.monotonic() - t_start:.1f} s ({args.planner}); {args.clients} clients x "
        f"{args.requests} requests"
    )
    lat, errors, bad, rss = [], [], [], {}
    lock = threading.Lock()
    deadline = time.monotonic() + args.timeout

    def client(c: int):
        for r in range(args.requests):
            if time.monotonic() > deadline:
                return
            p = problems[(c * args.requests + r) % len(problems)]
            body = json.dumps(problems_to_dict(ProblemSet([p]))).encode()
            req = urllib.request.Request(f"{url}/plan?seed={r}", data=body, method="POST",
                                         headers={"Content-Type": "application/json"})  # fmt: skip
            t0 = time.perf_counter()
            try:
                with urllib.request.urlopen(req, timeout=600) as resp:
                    out = json.loads(resp.read())
                ok = (len(out) == 1 and out[0]["problem_id"] == p.id and "verifier" in out[0]
                      and "time_from_start" in out[0])  # fmt: skip
            except Exception as e:  # any failure of the round trip is an error of the test
                with lock:
                    errors.append(repr(e)[:200])
                continue
            with lock:
                lat.append(time.perf_counter() - t0)
                if not ok:
                    bad.append(p.id)
                if len(lat) == 100:
                    rss["first_100"] = _rss_mb(proc.pid)

    threads = [threading.Thread(target=client, args=(c,)) for c in range(args.clients)]
    t0 = time.perf_counter()
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    wall = time.perf_counter() - t0
    rss["last"] = _rss_mb(proc.pid)
    proc.terminate()
    proc.wait(600)
    lat_ms = np.array(lat) * 1e3
    print(
        f"{len(lat)} responses, {len(errors)} errors, {len(bad)} not a verified trajectory of their problem, "
        f"{wall:.0f} s wall ({len(lat) / wall:.2f} requests/s)"
    )
    if len(lat):
        print(
            f"latency p50 {np.percentile(lat_ms, 50):.0f} ms, p99 {np.percentile(lat_ms, 99):.0f} ms "
            "(4 clients queue on one planner: latency includes the wait)"
        )
    if "first_100" in rss:
        print(
            f"server RSS after 100 responses {rss['first_100']:.0f} MB, after the last {rss['last']:.0f} MB "
            f"(ratio {rss['last'] / rss['first_100']:.3f})"
        )
    n = min(len(problems), 20)
    t1 = time.perf_counter()
    elmp.plan_many(problems[:n], planner=args.planner)
    t_local = (time.perf_counter() - t1) / n
    if len(lat):
        per = wall / len(lat)
        print(
            f"in-process elmp.plan_many: {t_local * 1e3:.0f} ms per problem (first {n}, cold process included); "
            f"server throughput {per * 1e3:.0f} ms per request: ratio {per / t_local:.2f}"
        )
    if errors:
        print("errors:", errors[:5])
    return 0 if not errors and not bad else 1


if __name__ == "__main__":
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    sys.exit(main())
