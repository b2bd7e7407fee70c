"""Interactive 3-D view of a plan in the browser: one self-contained HTML file (meshcat).

The page is meshcat's viewer (three.js; its JavaScript bundle, shipped in the
``meshcat`` package, is inlined, so the file opens offline) fed with meshcat scene
commands built here, without meshcat's server:

* the spacecraft as a box (:func:`ffplan.planner.viz.scene.base_box`) and the arm as
  cylinders between the joint origins and the end effector, with a sphere per joint
  (:func:`~ffplan.planner.viz.scene.link_segments`; our URDFs carry no meshes), each
  shape fixed in its pinocchio joint frame;
* the system centre of mass (black sphere), the planned end-effector path (orange
  line), the goal (red sphere) and the obstacles (grey);
* a meshcat animation: every joint frame's world placement at the plan sampled at
  ``fps`` [1/s] (:func:`ffplan.planner.results.sampling.sample_plan`), played in real
  time.  meshcat's controls (top right, opened) hold play / pause / reset, the time
  slider [s] and the speed (``timeScale``).

The scene commands are msgpack bytes (meshcat's wire format) inlined as base64 and
handed to ``viewer.handle_command_bytearray`` when the page loads.
"""
from __future__ import annotations

import base64
import html
import json
import logging
import webbrowser
from pathlib import Path

from types import SimpleNamespace

import numpy as np
import umsgpack

from ffplan.planner.results.export import check_output, write_output
from ffplan.planner.results.sampling import plan_robot
from ffplan.planner.viz import scene

log = logging.getLogger(__name__)

CAMERA_DISTANCE = 1.2    # camera distance / scene size; meshcat's camera has a 75 deg vertical field of view
SUFFIXES = (".html", ".htm")
ROOT = ("meshcat", "ffplan")
COLORS = {"base": 0x8fa8c8, "arm": 0x1f4e9c, "joint": 0xeeeeee, "ee": 0xe07b00, "com": 0x111111,
          "goal": 0xd62728, "obstacle": 0x7f7f7f}


def _meshcat() -> SimpleNamespace:
    """meshcat's scene classes (imported when a view is built: every ffplan command imports this
    module through the CLI, and meshcat loads IPython and zmq)."""
    import meshcat
    import meshcat.animation
    import meshcat.commands
    import meshcat.geometry
    import meshcat.path
    c = meshcat.commands
    return SimpleNamespace(g=meshcat.geometry, Animation=meshcat.animation.Animation,
                           Frame=meshcat.animation.AnimationFrameVisualizer, SetObject=c.SetObject,
                           SetTransform=c.SetTransform, SetProperty=c.SetProperty, SetAnimation=c.SetAnimation,
                           Path=meshcat.path.Path, assets=Path(meshcat.viewer_assets_path()))


def _path(mc: SimpleNamespace, *parts: str):
    return mc.Path(ROOT + tuple(parts))


def _segment_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Transform that puts a three.js cylinder (axis y, centred) on the segment a -> b. Shape (4, 4)."""
    d = b - a
    y = d / np.linalg.norm(d)
    helper = np.array([1.0, 0, 0]) if abs(y[0]) < 0.9 else np.array([0, 0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    T[:3, 3] = (a + b) / 2
    return T


def _translation(p) -> np.ndarray:
    T = np.eye(4)
    T[: len(p), 3] = p
    return T


def _material(mc, color: int, opacity: float = 1.0):
    return mc.g.MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1)


def _capsule_commands(mc, o: dict, name: str) -> list:
    """A capsule obstacle as a cylinder and two end spheres. meshcat commands."""
    c, ha = np.zeros(3), np.zeros(3)
    c[: len(o["center"])], ha[: len(o["half_axis"])] = o["center"], o["half_axis"]
    r, mat = float(o["radius"]), _material(mc, COLORS["obstacle"], 0.5)
    cmds = []
    for k, end in enumerate((c - ha, c + ha)):
        p = _path(mc, "obstacles", name, f"end{k}")
        cmds += [mc.SetObject(mc.g.Sphere(r), mat, p), mc.SetTransform(_translation(end), p)]
    if np.linalg.norm(ha) > 1e-9:
        p = _path(mc, "obstacles", name, "axis")
        cmds += [mc.SetObject(mc.g.Cylinder(float(2 * np.linalg.norm(ha)), r), mat, p),
                 mc.SetTransform(_segment_transform(c - ha, c + ha), p)]
    return cmds


def _static_commands(mc, robot, segs, box, ee_path, goal, obstacles, radius: float) -> list:
    """Scene objects (geometry fixed in the joint frames, plus the static scene). meshcat commands."""
    names = robot.model.names
    T_box = box.transform()
    if robot.planar:   # the arm moves in the plane z = 0: draw the plate just below it, not around it
        T_box[2, 3] = -(np.abs(box.rotation[2]) @ box.size / 2 + 2 * radius)
    p = _path(mc, "robot", "base", "box")
    cmds = [mc.SetObject(mc.g.Box(box.size.tolist()), _material(mc, COLORS["base"], 0.7), p),
            mc.SetTransform(T_box, p)]
    for j in range(2, robot.model.njoints):
        p = _path(mc, "robot", names[j], "joint")
        cmds.append(mc.SetObject(mc.g.Sphere(1.5 * radius), _material(mc, COLORS["joint"]), p))
    for k, (j, a, b) in enumerate(segs):
        if np.linalg.norm(b - a) < 1e-9:
            continue
        p = _path(mc, "robot", names[j], f"link{k}")
        cyl = mc.g.Cylinder(float(np.linalg.norm(b - a)), radius)
        cmds += [mc.SetObject(cyl, _material(mc, COLORS["arm"]), p), mc.SetTransform(_segment_transform(a, b), p)]
    ee = robot.model.frames[robot.ee_id]
    p = _path(mc, "robot", names[ee.parentJoint], "ee")
    cmds += [mc.SetObject(mc.g.Sphere(1.6 * radius), _material(mc, COLORS["ee"]), p),
             mc.SetTransform(np.asarray(ee.placement.homogeneous), p)]
    cmds.append(mc.SetObject(mc.g.Sphere(1.8 * radius), _material(mc, COLORS["com"]), _path(mc, "com")))
    rgb = np.array([(COLORS["ee"] >> s & 0xFF) / 255.0 for s in (16, 8, 0)], dtype=np.float32)
    path_pts = mc.g.PointsGeometry(ee_path.T.astype(np.float32),      # points take vertex colours
                                   color=np.repeat(rgb[:, None], len(ee_path), axis=1))
    cmds.append(mc.SetObject(mc.g.Line(path_pts, mc.g.LineBasicMaterial(color=COLORS["ee"])),
                             path=_path(mc, "ee_path", "line")))
    cmds.append(mc.SetObject(mc.g.Points(path_pts, mc.g.PointsMaterial(size=0.6 * radius, color=COLORS["ee"])),
                             path=_path(mc, "ee_path", "points")))     # WebGL lines are 1 px wide: dots show it
    if goal is not None:
        cmds += [mc.SetObject(mc.g.Sphere(2.2 * radius), _material(mc, COLORS["goal"], 0.45), _path(mc, "goal")),
                 mc.SetTransform(_translation(goal), _path(mc, "goal"))]
    for i, o in enumerate(obstacles):
        c = np.zeros(3)
        c[: len(o["center"])] = o["center"]
        if o["type"] == "capsule":
            cmds += _capsule_commands(mc, o, str(i))
            continue
        if o["type"] == "sphere":
            geom = mc.g.Sphere(float(o["radius"]))
        else:
            he = np.zeros(3)
            he[: len(o["half_extents"])] = o["half_extents"]
            if robot.planar and len(o["half_extents"]) == 2:
                he[2] = radius
            geom = mc.g.Box((2 * he).tolist())
        p = _path(mc, "obstacles", str(i))
        cmds += [mc.SetObject(geom, _material(mc, COLORS["obstacle"], 0.5), p),
                 mc.SetTransform(_translation(c), p)]
    return cmds


def _camera_commands(mc, lo: np.ndarray, hi: np.ndarray, planar: bool) -> list:
    """Camera aimed at the scene's centre from a distance that frames it (meshcat's camera node is y-up)."""
    centre = (lo + hi) / 2
    size = float(np.max(hi - lo))
    view = np.array([0.15, -0.9, 1.5]) if planar else np.array([1.2, -1.0, 0.7])   # from the camera to it
    d = view / np.linalg.norm(view) * size * CAMERA_DISTANCE     # the scene fills ~60 % of the height
    return [mc.SetTransform(_translation(centre), mc.Path(("Cameras", "default"))),
            mc.SetProperty("position", [float(d[0]), float(d[2]), float(-d[1])],
                        mc.Path(("Cameras", "default", "rotated", "<object>")))]


def scene_commands(plan, fps: int = scene.DEFAULT_FPS, obstacles=None) -> list[dict]:
    """The meshcat commands (lowered to dicts) that draw and animate the plan."""
    fps = scene.check_fps(fps)
    mc = _meshcat()
    robot = plan_robot(plan)
    s = scene.frame_samples(plan, fps)
    obs = scene.plan_obstacles(plan) if obstacles is None else scene.obstacle_dicts(obstacles)
    segs = scene.link_segments(robot)
    box = scene.base_box(robot)
    ee3 = np.zeros((len(s), 3))
    ee3[:, : s.ee.shape[1]] = s.ee
    g = plan.goal.get("ee_position") if isinstance(plan.goal, dict) else None
    goal = None if g is None else np.concatenate([np.asarray(g, dtype=float), np.zeros(3 - len(g))])
    arm_len = sum(float(np.linalg.norm(b - a)) for _, a, b in segs)
    radius = max(0.01, 0.014 * arm_len)
    anim = mc.Animation(default_framerate=fps)
    names = robot.model.names
    pts = [ee3, s.com]
    for k in range(len(s)):
        frame = float((s.t[k] - s.t[0]) * fps)
        oMi = scene.joint_placements(robot, s.base[k], s.q[k])
        mc.Frame(anim, _path(mc, "robot", "base"), frame).set_transform(oMi[1].homogeneous)
        for j in range(2, robot.model.njoints):
            mc.Frame(anim, _path(mc, "robot", names[j]), frame).set_transform(oMi[j].homogeneous)
        mc.Frame(anim, _path(mc, "com"), frame).set_transform(_translation(s.com[k]))
        pts.append(np.array([oMi[j].translation for j in range(1, robot.model.njoints)]))
        pts.append(scene.base_corners(robot, box, s.base[k]))
    if goal is not None:
        pts.append(goal[None])
    lo, hi = scene.scene_bounds(np.vstack(pts), margin=0.05)
    cmds = _static_commands(mc, robot, segs, box, ee3, goal, obs, radius)
    cmds += _camera_commands(mc, lo, hi, robot.planar)
    cmds.append(mc.SetAnimation(anim, play=True, repetitions=1))
    return [c.lower() for c in cmds]


def html_document(commands: list[dict], title: str) -> str:
    """The self-contained page: meshcat's JavaScript inlined, the commands as base64 msgpack."""
    js = (_meshcat().assets / "dist" / "main.min.js").read_text()
    blobs = json.dumps([base64.b64encode(umsgpack.packb(c)).decode() for c in commands])
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{html.escape(title)}</title>
<style>
body {{ margin: 0; background: #191970; }}
#meshcat-pane {{ width: calc(100vw - 250px); height: 100vh; overflow: hidden; }}   /* the controls: right */
#ffplan-title {{ position: absolute; left: 10px; top: 8px; font: 14px sans-serif; color: white;
  text-shadow: 0 0 3px black; pointer-events: none; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="ffplan-title">{html.escape(title)}<br><small>controls (top right): Animations - play, pause,
reset, time [s], timeScale; drag to orbit, scroll to zoom</small></div>
<script>
{js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var ffplanCommands = {blobs};
for (const b64 of ffplanCommands) {{
  viewer.handle_command_bytearray(Uint8Array.from(atob(b64), c => c.charCodeAt(0)));
}}
viewer.gui.open();
</script>
</body>
</html>
"""


def view_html(plan, fps: int = scene.DEFAULT_FPS, obstacles=None) -> str:
    """The plan's interactive 3-D view as one HTML document (see the module docstring)."""
    title = f"{plan.problem} ({plan.mode}, {plan.robot.get('urdf', '').split('/')[-1]})"
    return html_document(scene_commands(plan, fps=fps, obstacles=obstacles), title)


def write_view(plan, out, fps: int = scene.DEFAULT_FPS, obstacles=None, open_browser: bool = False,
               field: str = "output") -> Path:
    """Write :func:`view_html` to ``out`` (``.html``); open it in the default browser if asked."""
    p = check_output(out, field=field, suffixes=SUFFIXES)
    write_output(p, view_html(plan, fps=fps, obstacles=obstacles), field=field)
    log.info("3-D view of %s written to %s", plan.problem, p)
    if open_browser and not webbrowser.open(p.resolve().as_uri()):
        log.warning("no browser could be started; open %s yourself", p.resolve().as_uri())
    return p
