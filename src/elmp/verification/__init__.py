"""Whether a trajectory solves its problem, judged independently of every planner.

- :mod:`elmp.verification.collision`: the whole executed path (the time-parameterised spline a
  controller follows, and the straight segments between waypoints) checked continuously against
  the scene by the robot's and the tool's meshes, self pairs included;
- :mod:`elmp.verification.record`: one run's record — goal errors, collisions, smoothness, path
  lengths, times — and its ``success``;
- :mod:`elmp.verification.verify`: a planner's trajectory given its verdict (status, first
  collision), bounded in joint step and started at the problem's exact start;
- :mod:`elmp.verification.bullet` and :mod:`elmp.verification.audit`: pybullet's meshes as an
  independent second check, sampled at <= 0.005 rad per joint.

Nothing here imports a planner: planners (:mod:`elmp.planning`) and evaluation
(:mod:`elmp.evaluation`) both use it.
"""
