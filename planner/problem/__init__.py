"""Problem specifications: what to plan.

Modules: :mod:`~ffplan.planner.problem.spec` (the frozen dataclasses, :class:`Problem`),
:mod:`~ffplan.planner.problem.loading` (shipped TOML files, paths, inline tables,
:func:`load_problem`, :func:`deep_merge`, :func:`parse_set`),
:mod:`~ffplan.planner.problem.validation` (one reader per problem table, typed errors),
:mod:`~ffplan.planner.problem.fields` (typed field readers) and
:mod:`~ffplan.planner.problem.reach` (the goal's reachable shell).
"""

__all__: list[str] = []
