"""ffplan: optimal-control motion planning for free-floating and free-flying space robots.

The physics follows Dubowsky & Papadopoulos (1993), "The Kinematics, Dynamics,
and Control of Free-Flying and Free-Floating Space Robotic Systems".
"""
__version__ = "0.1.0"
