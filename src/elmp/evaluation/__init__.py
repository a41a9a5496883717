"""The MπNets evaluation protocol: trajectory collision checks and per-run metrics.

- :mod:`elmp.evaluation.collision`: continuous mesh-based collision checking of whole
  trajectories (robot + tool, independent of the sphere model), and the agreement of the mesh
  checker with the sphere model and pybullet;
- :mod:`elmp.evaluation.metrics`: SPARC smoothness, goal errors, path lengths, per-run records
  and the aggregated metrics file of ``docs/formats.md`` (with Wilson confidence intervals).
"""
