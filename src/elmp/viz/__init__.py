"""Viewers for problems and trajectories: a self-contained HTML page and a live viser server.

``export_html(problems, trajectories, path)`` writes one .html file that needs nothing at view
time (no network, no Python); ``view(problems, trajectories)`` serves the same content with
viser (``pip install viser``; imported only when called). :func:`main_view` is the body of
``elmp view TRAJ… [--problems FILE] [--html OUT]``.
"""

from elmp.viz.html import export_html, render_html
from elmp.viz.scene_data import build_views, load_trajectories, robot_visual, trajectory_from_dict
from elmp.viz.viewer import main_view, start_viewer, view

__all__ = [
    "build_views",
    "export_html",
    "load_trajectories",
    "main_view",
    "render_html",
    "robot_visual",
    "start_viewer",
    "trajectory_from_dict",
    "view",
]
