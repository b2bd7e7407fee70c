"""Robot variants for tests: copies of a shipped URDF with changed mass properties."""
from __future__ import annotations

import re

from ffplan.planner.model.robot import load_robot


def with_base_mass(robot, mass, tmp_path):
    """Copy of the robot's URDF with the spacecraft mass (and inertia, same plate) scaled."""
    txt = robot.urdf_path.read_text()
    m0 = robot.base_mass
    k = mass / m0
    base = re.search(r'<link name="base">.*?</link>', txt, re.S).group(0)
    new = re.sub(r'<mass value="[^"]+"/>', f'<mass value="{mass}"/>', base)
    new = re.sub(r'(i[xyz]{2})="([^"]+)"', lambda m: f'{m.group(1)}="{float(m.group(2)) * k:.9g}"', new)
    path = tmp_path / f"planar2_m{mass:g}.urdf"
    path.write_text(txt.replace(base, new))
    r = load_robot(path, "planar", "ee", name=f"planar2_m{mass:g}")
    assert abs(r.base_mass - mass) < 1e-12
    return r
