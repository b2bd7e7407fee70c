"""Killable planner worker processes, shared by batch planning and the planning service.

:class:`~ffplan.planner.pool.pool.WorkerPool` (bounded queue, deadlines that kill and replace a
worker, shutdown) runs tasks in :mod:`ffplan.planner.pool.worker` processes.  Not part of the
planner core: batch and the service use it, the core never imports it.
"""
from ffplan.planner.pool.pool import WorkerPool
from ffplan.planner.pool.task import TaskResult
from ffplan.planner.pool.worker import DEFAULT_TARGET, resolve_target

__all__ = ["DEFAULT_TARGET", "TaskResult", "WorkerPool", "resolve_target"]
