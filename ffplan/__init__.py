"""ffplan: optimal-control motion planning for free-floating and free-flying space robots.

The physics follows Dubowsky & Papadopoulos (1993), "The Kinematics, Dynamics,
and Control of Free-Flying and Free-Floating Space Robotic Systems".

The public face::

    from ffplan import plan, load_problem, replay
    p = plan("planar3-reach")            # a Plan, replayed by pinocchio
    p.save("p.json"); q = Plan.load("p.json")

The implementation lives in :mod:`ffplan.planner` (the planning core),
:mod:`ffplan.service` (the Zenoh front end) and :mod:`ffplan.problems` (the
shipped problems and robots, as data).
"""
__version__ = "0.1.0"
