"""A self-contained static HTML page of problems and trajectories (``elmp view --html OUT``).

:func:`export_html` writes one .html file holding everything it needs: the robot's link meshes
(float32 vertices / uint16 faces, base64), the per-waypoint link poses computed here with elmp's
FK (float32, base64), the scene and tool primitives, the target, optionally the collision spheres,
and a small WebGL2 renderer (``static/viewer.js``, part of elmp: no third-party code, no network
access at view time). The page has a play / pause button, a waypoint slider, a problem selector
when it shows several trajectories and a sphere toggle when exported with ``spheres=True``.

The JSON document sits in ``<script id="elmp-data" type="application/json">``; :func:`page_data`
builds it and :func:`read_page_data` reads it back (tests, scripts). Colours are fixed
(:data:`COLOURS`), so a screenshot can be checked pixel by pixel.
"""

from __future__ import annotations

import base64
import html as _html
import json
import math
import os
import re
from importlib import resources
from pathlib import Path

import numpy as np

from elmp.viz.scene_data import RobotVisual, Shape, ViewData, build_views

#: RGB in [0, 1]; hues are far apart (robot 30°, tool 132°, scene 216°, target 284°, spheres 52°)
#: and the background and grid are neutral grey
COLOURS = {
    "background": (0.94, 0.94, 0.94),
    "grid": (0.80, 0.80, 0.80),
    "robot": (0.95, 0.55, 0.15),
    "tool": (0.20, 0.70, 0.30),
    "scene": (0.35, 0.55, 0.85),
    "target": (0.70, 0.30, 0.85),
    "spheres": (0.95, 0.85, 0.20),
    "axis_x": (0.90, 0.10, 0.10),
    "axis_y": (0.10, 0.75, 0.10),
    "axis_z": (0.00, 0.00, 1.00),
    "path": (0.10, 0.10, 0.10),  # the TCP path
    "collision": (0.90, 0.05, 0.05),  # the first colliding waypoint and the obstacle it hits
}
#: default camera direction from the look-at point (radians; azimuth from +x towards +y)
CAMERA = {"azimuth": math.radians(-125.0), "elevation": math.radians(28.0)}

_DATA_RE = re.compile(r'<script id="elmp-data" type="application/json">(.*?)</script>', re.S)


def _b64(a: np.ndarray, dtype: str) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _m12(T: np.ndarray) -> list[float]:
    """The top three rows of a 4x4 pose, row-major (what viewer.js reads)."""
    return [round(float(x), 7) for x in np.asarray(T)[:3, :4].reshape(-1)]


def _shape(s: Shape) -> dict:
    return {"type": s.type, "name": s.name, "m": _m12(s.matrix), "s": [round(float(x), 7) for x in s.scale]}


def _robot_dict(visual: RobotVisual) -> dict:
    links = []
    for name, mesh in zip(visual.frame_names, visual.meshes):
        d = {"name": name}
        if mesh is not None:
            d["vertices"] = _b64(mesh.vertices, "<f4")
            wide = len(mesh.vertices) > 65535
            d["faces"] = _b64(mesh.faces, "<u4" if wide else "<u2")
            d["index_bytes"] = 4 if wide else 2
        links.append(d)
    spheres = [[int(k), *(round(float(x), 6) for x in s)] for k, s in zip(visual.sphere_frame, visual.spheres)]
    return {"name": visual.robot.name, "links": links, "spheres": spheres}


def _view_dict(v: ViewData, visual: RobotVisual) -> dict:
    T, K = v.frames.shape[:2]
    target = None if v.target is None else _m12(v.target)
    ghost = [] if v.target is None else [[k, _m12(v.target @ T_tcp_link)] for k, T_tcp_link in visual.ghost]
    return {
        "label": v.label,
        "problem_id": v.problem_id,
        "env": v.env,
        "planner": v.planner,
        "tool_name": v.tool_name,
        "dt": v.dt,
        "times": [round(float(t), 4) for t in v.clock],
        "n": int(T),
        "frames": _b64(v.frames[:, :, :3, :4].reshape(T, K, 12), "<f4"),
        "obstacles": [_shape(s) for s in v.obstacles],
        "cloud": None if v.cloud is None else {"n": len(v.cloud), "points": _b64(v.cloud, "<f4")},
        "tool": [_shape(s) for s in v.tool],
        "target": target,
        "ghost": ghost,
        "tool_spheres": [[round(float(x), 6) for x in s] for s in v.tool_spheres],
        "bounds": [*(round(float(x), 6) for x in v.centre), round(float(v.radius), 6)],
        "verdict": v.verdict,
    }


def page_data(visual: RobotVisual, views: list[ViewData], title: str = "elmp viewer") -> dict:
    """The JSON document the page embeds (see the module docstring)."""
    return {
        "format": "elmp.viewer/1",
        "title": title,
        "colours": {k: list(c) for k, c in COLOURS.items()},
        "camera": dict(CAMERA),
        "robot": _robot_dict(visual),
        "views": [_view_dict(v, visual) for v in views],
    }


def read_page_data(page: str | os.PathLike) -> dict:
    """The JSON document of a page written by :func:`export_html` (a path or the page's text)."""
    text = str(page)
    if not text.lstrip().startswith("<"):
        text = Path(page).read_text(encoding="utf-8")
    m = _DATA_RE.search(text)
    if m is None:
        raise ValueError("not an elmp viewer page: no elmp-data script")
    return json.loads(m.group(1))  # "\u003c" etc. are JSON escapes


def decode_frames(view: dict, n_links: int) -> np.ndarray:
    """(T, K, 4, 4) link poses of one view of :func:`read_page_data`'s document."""
    a = np.frombuffer(base64.b64decode(view["frames"]), dtype="<f4").reshape(view["n"], n_links, 3, 4)
    out = np.zeros((view["n"], n_links, 4, 4))
    out[:, :, :3] = a
    out[:, :, 3, 3] = 1.0
    return out


def _viewer_js() -> str:
    return (resources.files("elmp.viz") / "static" / "viewer.js").read_text(encoding="utf-8")


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="elmp">
<title>{title}</title>
<style>
html, body {{ margin: 0; height: 100%; overflow: hidden; background: {bg}; font: 13px system-ui, sans-serif; }}
#elmp-canvas {{ position: absolute; inset: 0; width: 100%; height: 100%; display: block; touch-action: none; }}
#elmp-ui {{ position: absolute; left: 8px; right: 8px; bottom: 8px; display: flex; gap: 8px; align-items: center;
  flex-wrap: wrap; padding: 6px 8px; background: rgba(255, 255, 255, 0.82); border-radius: 6px; color: #222; }}
#elmp-slider {{ flex: 1; min-width: 120px; }}
#elmp-time {{ font-variant-numeric: tabular-nums; min-width: 9em; }}
#elmp-head {{ position: absolute; left: 10px; top: 8px; color: #333; }}
#elmp-head b {{ font-size: 14px; }}
#elmp-error {{ position: absolute; left: 10px; top: 48px; color: #a00; }}
#elmp-verdict {{ font-weight: 600; }}
#elmp-verdict.ok {{ color: #1a7f37; }}
#elmp-verdict.bad {{ color: #b00; }}
#elmp-legend {{ position: absolute; right: 10px; top: 8px; background: rgba(255, 255, 255, 0.82); padding: 4px 8px;
  border-radius: 6px; line-height: 1.5; }}
#elmp-legend i {{ display: inline-block; width: 10px; height: 10px; margin-right: 5px; border-radius: 2px; }}
</style>
</head>
<body>
<canvas id="elmp-canvas"></canvas>
<div id="elmp-head"><b>{title}</b><br><span id="elmp-info"></span><br><span id="elmp-verdict"></span></div>
<div id="elmp-legend">{legend}</div>
<div id="elmp-error"></div>
<div id="elmp-ui">
<select id="elmp-problem" title="problem ([ and ])"></select>
<button id="elmp-play" title="play / pause (space)">pause</button>
<input id="elmp-slider" type="range" min="0" max="0" step="1" value="0" title="waypoint (arrow keys)">
<span id="elmp-time"></span>
<label id="elmp-spheres-label"><input id="elmp-spheres" type="checkbox"> collision spheres</label>
</div>
<script id="elmp-data" type="application/json">{data}</script>
<script>
{js}
</script>
</body>
</html>
"""


def _legend() -> str:
    items = [("robot", "robot"), ("tool", "tool"), ("scene", "obstacles"), ("target", "target (gripper + tool)"),
             ("path", "TCP path"), ("collision", "first collision")]  # fmt: skip
    return "<br>".join(f'<i style="background:{_hex(COLOURS[k])}"></i>{name}' for k, name in items)


def _hex(c) -> str:
    return "#" + "".join(f"{round(255 * x):02x}" for x in c)


def render_html(problems, trajectories=None, spheres: bool = False, title: str = "elmp viewer", robot=None) -> str:
    """The page's text; see :func:`export_html`."""
    visual, views = build_views(problems, trajectories, spheres=spheres, robot=robot)
    data = json.dumps(page_data(visual, views, title), separators=(",", ":"), allow_nan=False)
    return _PAGE.format(
        title=_html.escape(title),
        legend=_legend(),
        bg=_hex(COLOURS["background"]),
        # every <, > and & as a JSON escape: no text in the data (an id such as "<!--<script>")
        # can end the script element or open a comment inside it
        data=data.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026"),
        js=_viewer_js(),
    )


def export_html(
    problems,
    trajectories=None,
    path: str | os.PathLike = "elmp-view.html",
    spheres: bool = False,
    title: str = "elmp viewer",
    robot=None,
) -> Path:
    """Write one self-contained HTML page showing ``trajectories`` in their ``problems``.

    ``problems``: a ProblemSet, a list of Problem, one Problem or None (robot only).
    ``trajectories``: None (each problem at its start), or a list of Trajectory (matched by
    ``problem_id``) or of (T, 7) arrays (matched by position). ``spheres`` adds the robot's
    collision spheres and the tool's (toggled in the page). Returns the path written (atomically).
    Raises :class:`elmp.errors.InputError` naming the field for bad input."""
    from elmp.files import atomic_write_text

    text = render_html(problems, trajectories, spheres=spheres, title=title, robot=robot)
    target = Path(path)
    atomic_write_text(target, text)
    return target


__all__ = ["CAMERA", "COLOURS", "decode_frames", "export_html", "page_data", "read_page_data", "render_html"]
