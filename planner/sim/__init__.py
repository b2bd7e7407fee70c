"""Closed-loop execution of plans on the torque-level dynamics (``ffplan simulate``).

- :mod:`~ffplan.planner.sim.execute` — fly a plan with a controller and report.
- :mod:`~ffplan.planner.sim.control` — the paper's controllers
  (frame kinematics in :mod:`~ffplan.planner.sim.frames`).
- :mod:`~ffplan.planner.sim.reference` — the plan's desired motion on the control grid.
- :mod:`~ffplan.planner.sim.closed_loop` — the plant under a controller, saturated and recorded.
- :mod:`~ffplan.planner.sim.model_error` — a controller model with wrong mass properties.
- :mod:`~ffplan.planner.sim.joint_plans` — plans from given joint trajectories.
"""

__all__: list[str] = []
