"""Analysis of a robot: the Virtual Manipulator, workspaces, singularities, PDW / PIW, the EDM.

- :mod:`~ffplan.planner.analysis.vm` — the Virtual Manipulator (Sec. IV-A).
- :mod:`~ffplan.planner.analysis.workspace` — fixed, constrained and free workspaces (Sec. IV-B).
- :mod:`~ffplan.planner.analysis.edm` — the Enhanced Disturbance Map (Sec. V-A).
- :mod:`~ffplan.planner.analysis.jacobians`, :mod:`~ffplan.planner.analysis.zero_set` — the
  Jacobians whose rank loss is a singularity, and the numerics that find their zero sets.
- :mod:`~ffplan.planner.analysis.singularity` — the singular set (searches in
  :mod:`~ffplan.planner.analysis.singular_grid`, :mod:`~ffplan.planner.analysis.singular_traced`,
  :mod:`~ffplan.planner.analysis.singular_sampled`; the record in
  :mod:`~ffplan.planner.analysis.singular_set`).
- :mod:`~ffplan.planner.analysis.reach`, :mod:`~ffplan.planner.analysis.intervals` — reachable
  radii and radius-interval algebra.
- :mod:`~ffplan.planner.analysis.piw` — PDW / PIW analysis and the planning PIW
  (:mod:`~ffplan.planner.analysis.piw_result`, cached by :mod:`~ffplan.planner.analysis.piw_cache`);
  :mod:`~ffplan.planner.analysis.piw_path` — paths inside one PIW interval.
"""

__all__: list[str] = []
