"""Batch planning: many cases in worker processes or on the service, resumable, with a summary.

Modules: :mod:`~ffplan.planner.batch.cases` (a case and its id), :mod:`~ffplan.planner.batch.casefile`
(JSON Lines), :mod:`~ffplan.planner.batch.generate` (random goals, grids),
:mod:`~ffplan.planner.batch.runner` (:func:`~ffplan.planner.batch.runner.run_batch`),
:mod:`~ffplan.planner.batch.store`, :mod:`~ffplan.planner.batch.settings`, :mod:`~ffplan.planner.batch.resume`,
:mod:`~ffplan.planner.batch.writer`, :mod:`~ffplan.planner.batch.report`,
:mod:`~ffplan.planner.batch.progress`.
"""

__all__: list[str] = []
