"""The baselines of the paper's fuel experiment and the comparison with the OCP.

- :mod:`~ffplan.planner.baselines.baseline` — the EDM and arbitrary paths as plans.
- :mod:`~ffplan.planner.baselines.task` — what they plan (robot, start, goal F, time).
- :mod:`~ffplan.planner.baselines.edm_path`, :mod:`~ffplan.planner.baselines.edm_shortest`,
  :mod:`~ffplan.planner.baselines.straight_path` — the joint paths
  (:mod:`~ffplan.planner.baselines.geometric_path`), timed by
  :mod:`~ffplan.planner.baselines.time_law`.
- :mod:`~ffplan.planner.baselines.compare` — arbitrary vs EDM vs OCP (``ffplan compare``).
- :mod:`~ffplan.planner.baselines.study` — the same over many seeded goals (``ffplan compare --goals N``).
"""

__all__: list[str] = []
