"""ffplan.planner.viz.viewer and ``ffplan view``: a self-contained meshcat page with the plan's animation."""
from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
import umsgpack

from browser_util import assert_not_blank, screenshot
from plan_util import make_plan

from ffplan.planner.cli.main import main
from ffplan.planner.errors import InvalidRequestError
from ffplan.planner.viz import viewer as vw

EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", re.I)
BUDGET_MS = 5000


def _commands(text: str) -> list[dict]:
    blobs = json.loads(re.search(r"var ffplanCommands = (\[.*?\]);", text, re.S).group(1))
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module", params=[("planar3", "free-floating"), ("spatial7", "free-flying")],
                ids=lambda c: c[0])
def view(request, tmp_path_factory):
    plan = make_plan(*request.param, T=2.0, N=10, problem="planar3-obstacle" if request.param[0] == "planar3"
                     else "test-motion")
    return plan, vw.write_view(plan, tmp_path_factory.mktemp("view") / "v.html", fps=5)


def test_page_is_self_contained(view):
    _, path = view
    text = path.read_text()
    assert not EXTERNAL.search(text)
    assert "MeshCat.Viewer" in text and len(text) > 500_000         # meshcat's bundle is inlined


def test_page_holds_the_animation(view):
    plan, path = view
    cmds = _commands(path.read_text())
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    clips = {a["path"]: a["clip"] for a in anims[0]["animations"]}
    names = plan.joint_names
    assert {f"/meshcat/ffplan/robot/{n}" for n in ["base", *names]} <= set(clips)
    for clip in clips.values():
        assert clip["fps"] == 5
        for track in clip["tracks"]:
            assert len(track["keys"]) == 11                       # 2 s at 5 key frames per second
            assert track["keys"][-1]["time"] == pytest.approx(10.0)
    # the last key frame puts the end effector's joint where the plan ends
    objects = {c["path"]: c for c in cmds if c["type"] == "set_object"}
    assert any(p.startswith("/meshcat/ffplan/robot/base/box") for p in objects)
    assert "/meshcat/ffplan/goal" in objects
    if plan.robot["urdf"].endswith("planar3.urdf"):
        assert "/meshcat/ffplan/obstacles/0" in objects


def test_last_key_frame_matches_the_plan(view):
    plan, path = view
    cmds = _commands(path.read_text())
    clips = {a["path"]: a["clip"] for c in cmds if c["type"] == "set_animation" for a in c["animations"]}
    last = plan.joint_names[-1]
    pos = {t["name"]: t["keys"][-1]["value"] for t in clips[f"/meshcat/ffplan/robot/{last}"]["tracks"]}
    from ffplan.planner.results.replay import robot_for_plan
    from ffplan.planner.viz import scene
    robot = robot_for_plan(plan)
    oMi = scene.joint_placements(robot, plan.base[-1], plan.q[-1])
    np.testing.assert_allclose(pos[".position"], oMi[-1].translation, atol=1e-9)


@pytest.fixture(scope="module")
def empty_scene(tmp_path_factory):
    """A screenshot of the same page with nothing in the scene."""
    d = tmp_path_factory.mktemp("empty")
    (d / "empty.html").write_text(vw.html_document([], "empty"))
    return screenshot(d / "empty.html", d / "empty.png", budget_ms=BUDGET_MS)


def test_page_renders_the_robot_in_a_real_browser(view, empty_scene, tmp_path):
    _, path = view
    img = screenshot(path, tmp_path / "view.png", budget_ms=BUDGET_MS)
    assert_not_blank(img)
    ref = empty_scene
    drawn = np.any(np.abs(img.astype(int) - ref.astype(int)) > 30, axis=2)
    drawn[:60, :] = False                                         # the title differs
    assert drawn.mean() > 0.01, f"the scene changed only {drawn.mean():.2%} of the pixels"


def test_bad_output(tmp_path):
    plan = make_plan()
    with pytest.raises(InvalidRequestError):
        vw.write_view(plan, tmp_path / "v.png")
    with pytest.raises(InvalidRequestError) as e:
        vw.write_view(plan, tmp_path / "missing" / "v.html")
    assert "missing" in str(e.value)


def test_cli_view_default_output_and_open(tmp_path, capsys, monkeypatch):
    opened = []
    monkeypatch.setattr(vw.webbrowser, "open", lambda url: opened.append(url) or True)
    path = make_plan().save(tmp_path / "p.json")
    assert main(["view", str(path), "--fps", "4"]) == 0
    assert (tmp_path / "p.html").is_file() and opened == []
    assert main(["view", str(path), "-o", str(tmp_path / "w.html"), "--open"]) == 0
    assert opened == [(tmp_path / "w.html").resolve().as_uri()]
    assert "opened" in capsys.readouterr().out
    assert main(["view", str(path), "--fps", "x"]) == 2
    assert "--fps" in capsys.readouterr().err
