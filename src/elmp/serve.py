"""``elmp serve``: a planning server on loopback, the model, checkers and workers kept warm.

- ``GET /health`` → 200 ``{"status": "ok", "planner": NAME}`` once the planner is warm;
- ``POST /plan`` with a problem-set document (``elmp.problems/1``, one or more problems; query
  ``seed``, ``velocity_scale``, ``acceleration_scale``) → 200 and a JSON list of trajectory
  objects (``elmp.trajectory/1``: verified and timed exactly as ``elmp plan`` writes them);
  400 ``{"error": "field: reason"}`` for a malformed body; 413 over the size limit (by its
  declared length, or as soon as the streamed body passes it).

Requests are planned one at a time (a lock around the planner: one model state is never used by
two requests at once); the HTTP layer (FastAPI on uvicorn) queues the rest. On SIGTERM uvicorn
stops accepting connections and lets the request in flight finish before the process exits.
:class:`Client` is the Python side: ``Client(url).plan(problem)`` takes the arguments of
:func:`elmp.plan` and returns the same :class:`~elmp.types.Trajectory`.
"""

# (no `from __future__ import annotations`: FastAPI reads the endpoints' annotations as objects)
import json
import threading

from elmp.errors import InputError

MAX_BODY_BYTES = 16 * 2**20  # a problem set with a dense point cloud inline fits; more is refused (413)
MAX_PROBLEMS_PER_REQUEST = 256


def make_app(planner: str = "hybrid", checkpoint=None, max_body_bytes: int = MAX_BODY_BYTES,
             warm: bool = True, **options):  # fmt: skip
    """The FastAPI application (the planner built, and warmed on a sampled problem, before the
    first request is answered when ``warm``)."""
    from fastapi import FastAPI, Request
    from fastapi.responses import JSONResponse, Response

    from elmp.api import plan_and_finish
    from elmp.planning.registry import get_planner
    from elmp.problems.io import problems_from_dict
    from elmp.robot.description import default_robot, robot_ref, use_robot
    from elmp.timing import check_scale

    robot = default_robot()  # the server's robot (elmp serve --robot): every request must be for it
    p = get_planner(planner, checkpoint=checkpoint, **options)
    lock = threading.Lock()
    state = {"ready": False, "served": 0}
    if warm:
        from elmp.planning.timing_worker import warm as warm_timing
        from elmp.problems.sampling import sample_problems

        warm_timing()  # (its start-up on the second core while the planner warms)
        [probe] = sample_problems("tabletop", 1, seed=9999)
        plan_and_finish(p, [probe], 0)
    state["ready"] = True
    app = FastAPI(title="elmp", docs_url=None, redoc_url=None, openapi_url=None)

    def error(status: int, message: str):
        return JSONResponse({"error": message}, status_code=status)

    @app.get("/health")
    async def health():  # (async: never queued behind planning requests in the thread pool)
        if not state["ready"]:
            return error(503, "warming up")
        return {"status": "ok", "planner": p.name, "served": state["served"]}

    @app.post("/plan")
    async def plan(request: Request):
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > max_body_bytes:
            return error(413, f"body of {int(declared):,} bytes; at most {max_body_bytes:,}")
        body = bytearray()
        async for chunk in request.stream():
            body += chunk
            if len(body) > max_body_bytes:
                return error(413, f"body over {max_body_bytes:,} bytes")
        try:
            q = request.query_params
            seed = _int_param(q.get("seed", "0"), "seed")
            scales = {k: check_scale(q[k], k) for k in ("velocity_scale", "acceleration_scale") if k in q}
            try:
                doc = json.loads(bytes(body).decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
                raise InputError(f"not a JSON document ({type(e).__name__})", "body") from None
            theirs = doc.get("robot", "panda") if isinstance(doc, dict) else "panda"
            if theirs != robot_ref(robot):  # (before the problems are read against another robot's limits)
                raise InputError(f"this server plans for robot {robot_ref(robot)!r}, not {str(theirs)[:80]!r} (elmp "
                                 "serve --robot)", "robot")  # fmt: skip
            problems = problems_from_dict(doc).problems
            if not problems:
                raise InputError("holds no problems", "problems")
            if len(problems) > MAX_PROBLEMS_PER_REQUEST:
                raise InputError(f"at most {MAX_PROBLEMS_PER_REQUEST} problems per request, got {len(problems)}",
                                 "problems")  # fmt: skip
        except InputError as e:
            return error(400, str(e))
        from starlette.concurrency import run_in_threadpool

        def work():
            with lock, use_robot(robot):  # (a worker thread does not inherit the robot context)
                out = plan_and_finish(p, problems, seed, **scales)
                state["served"] += 1
                return out

        try:
            trajectories = await run_in_threadpool(work)
        except InputError as e:  # found while planning (e.g. a problem's own scaling factor)
            return error(400, str(e))
        return Response(_dumps([t.to_dict() for t in trajectories]), media_type="application/json")

    return app


def _int_param(text: str, name: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise InputError(f"expected an integer, got {text[:40]!r}", name) from None
    if not 0 <= v < 2**63:
        raise InputError(f"must be in [0, 2^63), got {v}", name)
    return v


def _dumps(obj) -> str:
    from elmp.evaluation.runner import dumps

    return dumps(obj, indent=None)


def serve(host: str = "127.0.0.1", port: int = 8765, planner: str = "hybrid", checkpoint=None,
          max_body_bytes: int = MAX_BODY_BYTES, **options) -> None:  # fmt: skip
    """Build the app and serve it until SIGTERM / SIGINT (graceful: the request in flight is
    answered first)."""
    import uvicorn

    app = make_app(planner, checkpoint, max_body_bytes, **options)
    print(f"elmp serve: {planner} ready on http://{host}:{port} (POST /plan, GET /health)", flush=True)
    uvicorn.run(app, host=host, port=port, log_level="warning", timeout_graceful_shutdown=600)


class Client:
    """A client of ``elmp serve``: ``Client("http://127.0.0.1:8765").plan(problem)`` takes the
    arguments of :func:`elmp.plan` (a Problem or its parts) and returns the verified, timed
    :class:`~elmp.types.Trajectory`; :meth:`plan_many` a list. Errors of the server's 400 / 413
    are :class:`~elmp.errors.InputError` with its message."""

    def __init__(self, url: str = "http://127.0.0.1:8765", timeout: float = 600.0):
        self.url = url.rstrip("/")
        self.timeout = timeout

    def health(self) -> dict:
        import urllib.request

        with urllib.request.urlopen(f"{self.url}/health", timeout=self.timeout) as r:
            return json.loads(r.read())

    def plan_many(self, problems, seed: int = 0, velocity_scale=None, acceleration_scale=None) -> list:
        import urllib.error
        import urllib.parse
        import urllib.request

        from elmp.planning.base import as_problems
        from elmp.problems.io import ProblemSet, problems_to_dict
        from elmp.robot.description import robot_ref
        from elmp.types import Trajectory

        problems = as_problems(problems)
        query = {"seed": seed}
        for k, v in (("velocity_scale", velocity_scale), ("acceleration_scale", acceleration_scale)):
            if v is not None:
                query[k] = v
        body = _dumps(problems_to_dict(ProblemSet(list(problems), robot=robot_ref()))).encode()
        req = urllib.request.Request(f"{self.url}/plan?{urllib.parse.urlencode(query)}", data=body, method="POST",
                                     headers={"Content-Type": "application/json"})  # fmt: skip
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return [Trajectory.from_dict(d, f"[{i}]") for i, d in enumerate(json.loads(r.read()))]
        except urllib.error.HTTPError as e:
            if e.code in (400, 413):
                raise InputError(json.loads(e.read()).get("error", str(e)), "request") from None
            raise

    def plan(
        self,
        problem=None,
        *,
        scene=None,
        tool=None,
        start=None,
        target=None,
        seed: int = 0,
        velocity_scale=None,
        acceleration_scale=None,
    ):
        from elmp.api import as_problem

        return self.plan_many([as_problem(problem, scene, tool, start, target)], seed, velocity_scale,
                              acceleration_scale)[0]  # fmt: skip
