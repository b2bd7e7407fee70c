"""The robot model layer: the robot and its base-pose conventions, zero-momentum kinematics, the
CasADi twin, simulation, resolved-rate motion and the arm's clearance geometry.

- :mod:`~ffplan.planner.model.robot` — :class:`Robot`, loading, base pose helpers.
- :mod:`~ffplan.planner.model.momentum` — Z, J*, H*, c*, sigma_min, the jet wrench (pinocchio).
- :mod:`~ffplan.planner.model.twin` — the same quantities as CasADi functions.
- :mod:`~ffplan.planner.model.simulate` — forward simulation (free-floating, free-flying, torques).
- :mod:`~ffplan.planner.model.resolved_rate` — the resolved-rate law and its integration.
- :mod:`~ffplan.planner.model.geometry` — arm segments and obstacle clearance.
- :mod:`~ffplan.planner.model.kept` — results kept per robot (the memos of batched passes and
  of the start's sigma_min and goal IK).
"""

__all__: list[str] = []
