"""``elmp serve`` on loopback: the round trip, the client against ``elmp.plan``, malformed and
oversized requests, and SIGTERM with a request in flight (answered, then a clean exit)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

import elmp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server():
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "elmp.cli", "serve", "--planner", "rrtconnect", "--port", str(port),
                             "--max-body-mb", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                if json.loads(r.read())["status"] == "ok":
                    break
        except (urllib.error.URLError, ConnectionError, OSError):
            if proc.poll() is not None:
                raise AssertionError(proc.stderr.read()) from None
            time.sleep(0.5)
    else:
        proc.kill()
        raise AssertionError("the server did not come up")
    yield proc, url
    if proc.poll() is None:
        proc.kill()
        proc.wait(30)


@pytest.fixture(scope="module")
def problem():
    [p] = elmp.sample_problems("tabletop", 1, seed=9001)
    return p


def _post(url, body: bytes, timeout=300):
    req = urllib.request.Request(f"{url}/plan", data=body, method="POST", headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def _doc(problems) -> bytes:
    from elmp.problems.io import ProblemSet, problems_to_dict

    return json.dumps(problems_to_dict(ProblemSet(list(problems)))).encode()


def test_health_and_round_trip(server, problem):
    _, url = server
    health = elmp.Client(url).health()
    assert health["status"] == "ok" and health["planner"] == "rrtconnect"
    status, out = _post(url, _doc([problem]))
    assert status == 200 and isinstance(out, list) and len(out) == 1
    t = out[0]
    assert t["format"] == "elmp.trajectory/1" and t["problem_id"] == problem.id
    assert t["success"] and t["verifier"] == "continuous-spline+linear"
    assert len(t["time_from_start"]) == len(t["configurations"])


def test_the_client_equals_elmp_plan(server, problem):
    _, url = server
    remote = elmp.Client(url).plan(problem)
    local = elmp.plan(problem, planner="rrtconnect")
    assert remote.problem_id == local.problem_id and remote.extras["status"] == local.extras["status"]
    np.testing.assert_allclose(remote.configurations, local.configurations, atol=1e-9)
    np.testing.assert_allclose(remote.extras["time_from_start"], local.extras["time_from_start"], atol=1e-5)


def test_malformed_and_oversized_requests(server, problem):
    _, url = server
    status, out = _post(url, b"{not json")
    assert status == 400 and "body" in out["error"]
    d = json.loads(_doc([problem]))
    d["problems"][0]["start"] = [0.0] * 6
    status, out = _post(url, json.dumps(d).encode())
    assert status == 400 and "start" in out["error"]
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", int(url.rsplit(":", 1)[1]), timeout=60)
    conn.putrequest("POST", "/plan")
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Content-Length", str(2 * 2**20))  # over the server's 1 MB: refused by the header alone
    conn.endheaders()
    r = conn.getresponse()
    assert r.status == 413 and "at most" in json.loads(r.read())["error"]
    conn.close()
    d3 = json.loads(_doc([problem]))
    d3["robot"] = "iiwa7"  # a problem set of another robot than the server's: refused, naming the field
    status, out = _post(url, json.dumps(d3).encode())
    assert status == 400 and out["error"].startswith("robot:") and "iiwa7" in out["error"]
    d2 = json.loads(_doc([problem]))
    d2["problems"][0]["velocity_scale"] = 5  # refused while planning: still a 400 naming it
    status, out = _post(url, json.dumps(d2).encode())
    assert status == 400 and "velocity_scale" in out["error"]
    with pytest.raises(elmp.InputError, match="start"):
        elmp.Client(url).plan(d["problems"][0] | {"start": [0.0] * 6})


def test_sigterm_answers_the_request_in_flight_then_exits(server, problem):
    proc, url = server
    result = {}

    def request():
        result["response"] = _post(url, _doc(elmp.sample_problems("cubby", 2, seed=9002)))

    th = threading.Thread(target=request)
    th.start()
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    th.join(300)
    status, out = result["response"]
    assert status == 200 and len(out) == 2
    assert proc.wait(60) == 0
