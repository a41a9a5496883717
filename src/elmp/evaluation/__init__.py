"""The MπNets evaluation protocol over a problem set: plan every problem, judge every run, report.

- :mod:`elmp.evaluation.runner`: plans a problem file with any planner (:mod:`elmp.planning`),
  judges each trajectory (:mod:`elmp.verification.record`), journals progress, writes the metrics,
  records and trajectory files;
- :mod:`elmp.evaluation.metrics`: the metrics file — per-run records aggregated, overall and per
  environment, with Wilson intervals; paired comparisons of two planners;
- :mod:`elmp.evaluation.report`: the comparison page and tables of several metrics files;
- :mod:`elmp.evaluation.benchmark_sets`: the fixed held-out / hard / unseen problem sets;
- :mod:`elmp.evaluation.agreement`: the mesh checker against the sphere model and pybullet.
"""
