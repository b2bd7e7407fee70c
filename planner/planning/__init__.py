"""Planning: from a problem to a replayed plan.

:mod:`~ffplan.planner.planning.session` (the :class:`Planner` session and ``plan()``) runs
the pipeline of :mod:`~ffplan.planner.planning.pipeline`: request (load / validate), builds
(cached NLPs), guess (seed or warm start, :mod:`~ffplan.planner.planning.seed`,
:mod:`~ffplan.planner.planning.warmstart`), attempt (Ipopt, lazy singularity margin),
trajectory and metrics (plan arrays), verify (the checks that gate "solved") and diagnosis
(an INFEASIBLE fixed duration).
"""

__all__: list[str] = []
