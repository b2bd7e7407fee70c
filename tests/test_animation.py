"""ffplan.planner.viz.animation and ``ffplan animate``: GIF frames, self-contained HTML, a real browser."""
from __future__ import annotations

import re

import matplotlib.animation
import numpy as np
import pytest
from PIL import Image

from browser_util import assert_not_blank, screenshot
from plan_util import make_plan

from ffplan.planner.cli.main import main
from ffplan.planner.errors import InvalidRequestError, PlanFileError
from ffplan.planner.results.plan import Plan
from ffplan.planner.viz import animation as an

EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", re.I)
# Frame rates of the test animations [1/s]: low, since every frame is a matplotlib draw (~1 s on a
# loaded machine); the frame counts asserted below are still T * fps + 1 (the last frame at T).
GIF_FPS = 2
HTML_FPS = 3


@pytest.fixture(scope="module")
def planar():
    return make_plan("planar3", "free-floating", T=2.0, N=10, problem="planar3-obstacle")


@pytest.fixture(scope="module")
def planar_html(planar, tmp_path_factory):
    return an.animate_plan(planar, tmp_path_factory.mktemp("anim") / "a.html", fps=HTML_FPS)


def test_gif_has_one_frame_per_sample(planar, tmp_path):
    out = an.animate_plan(planar, tmp_path / "a.gif", fps=GIF_FPS)
    im = Image.open(out)
    assert im.format == "GIF" and im.n_frames == 5              # 2 s at 2 fps, the last frame at T
    im.seek(0)
    assert im.info["duration"] == 500
    first = np.asarray(im.convert("RGB"))
    im.seek(im.n_frames - 1)
    last = np.asarray(im.convert("RGB"))
    assert_not_blank(first)
    assert np.any(first != last)                                # the robot moved


def test_spatial_gif(tmp_path):
    out = an.animate_plan(make_plan("spatial7", "free-flying", T=1.0, N=4), tmp_path / "s.gif", fps=3)
    assert Image.open(out).n_frames == 4


def test_html_is_self_contained(planar_html):
    text = planar_html.read_text()
    assert text.startswith("<!DOCTYPE html>")
    assert not EXTERNAL.search(text), EXTERNAL.search(text).group(0)
    assert "font-awesome" not in text and "<svg" in text        # the player's icons are inline
    assert text.count("data:image/png;base64,") == 7            # 2 s at 3 fps, inlined


def test_html_renders_in_a_real_browser(planar_html, tmp_path):
    img = screenshot(planar_html, tmp_path / "shot.png")
    assert_not_blank(img)
    # the first frame's drawing (not only the player's controls) is on the page: its blue arm
    arm = (img[..., 2] > 120) & (img[..., 0] < 80) & (img[..., 1] < 110)
    assert arm.sum() > 300, f"{arm.sum()} arm-blue pixels"


def test_mp4_without_ffmpeg_is_a_clear_error(planar, tmp_path, monkeypatch):
    monkeypatch.setattr(matplotlib.animation.writers, "is_available", lambda name: False)
    with pytest.raises(InvalidRequestError) as e:
        an.animate_plan(planar, tmp_path / "a.mp4", fps=2)
    assert "ffmpeg" in str(e.value) and e.value.field == "output"
    assert not (tmp_path / "a.mp4").exists()


def test_bad_output_and_fps(planar, tmp_path):
    with pytest.raises(InvalidRequestError) as e:
        an.animate_plan(planar, tmp_path / "a.png")
    assert ".gif" in str(e.value)
    with pytest.raises(InvalidRequestError) as e:
        an.animate_plan(planar, tmp_path / "missing" / "a.gif")
    assert "missing" in str(e.value)
    with pytest.raises(InvalidRequestError):
        an.animate_plan(planar, tmp_path / "a.gif", fps=0)


def test_a_failed_plan_has_nothing_to_animate(planar, tmp_path):
    failed = Plan.from_dict({**planar.to_dict(), "status": "failed", "t": [], "q": [], "qd": [], "base": [],
                             "ee": []})
    with pytest.raises(PlanFileError):
        an.animate_plan(failed, tmp_path / "a.gif")


def test_cli_animate(tmp_path, capsys):
    short = make_plan("planar3", "free-floating", T=1.0, N=4, problem="planar3-obstacle")   # few frames
    path = str(short.save(tmp_path / "p.json"))
    assert main(["animate", path, "-o", str(tmp_path / "a.gif"), "--fps", "2"]) == 0
    assert Image.open(tmp_path / "a.gif").n_frames == 3             # 1 s at 2 fps, the last frame at T
    assert "written to" in capsys.readouterr().out
    assert main(["animate", path, "-o", str(tmp_path / "a.gif"), "--fps", "0"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--fps" in err
    assert main(["animate", path, "-o", str(tmp_path / "a.avi")]) == 2
    assert "-o" in capsys.readouterr().err
