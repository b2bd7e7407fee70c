"""The planning core of ffplan: model, analysis, problem, OCP, planning, results.

Layers (each imports only those above it):

- :mod:`~ffplan.planner.model`: the robot, zero-momentum kinematics, the CasADi twin, simulation.
- :mod:`~ffplan.planner.analysis`: Virtual Manipulator, workspaces, singular sets, PIW, EDM.
- :mod:`~ffplan.planner.problem`: problem specifications, loading, validation.
- :mod:`~ffplan.planner.ocp`: the optimal-control problem, its transcription and solve.
- :mod:`~ffplan.planner.planning`: seeds, warm starts, the plan pipeline.
- :mod:`~ffplan.planner.results`: the plan, its replay, fuel.

Beside the core: :mod:`~ffplan.planner.baselines`, :mod:`~ffplan.planner.sim`,
:mod:`~ffplan.planner.batch`, :mod:`~ffplan.planner.pool` (worker processes of batch and the
service), :mod:`~ffplan.planner.viz`, :mod:`~ffplan.planner.cli`.
"""
