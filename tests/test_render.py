"""Off-screen rendering: the video has the frames it says, and they show the spool move."""
import math

import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from valve2d import PAPER, Run, Sine, simulate
from valve2d.sim import render
from valve2d.sim.errors import Valve2dError

WIDTH, HEIGHT = 480, 270
# the spool land, below the text panels and above the strip chart at 480 x 270
LAND_ROWS, LAND_COLS = slice(72, 200), slice(40, 440)
FREQUENCY_HZ = 50.0


@pytest.fixture(scope="module")
def sine_run():
    """25 % of full stroke at 50 Hz for 40 ms: two periods, the second one steady."""
    return simulate(Run(Sine(0.25 * PAPER.full_stroke, FREQUENCY_HZ), 0.04,
                        label="sine 0.25 of full stroke at 50 Hz"))


def _frames(path):
    with imageio.get_reader(str(path)) as reader:
        return np.array([frame for frame in reader]).astype(float)


def _land_difference(a, b):
    return float(np.mean(np.abs(a[LAND_ROWS, LAND_COLS] - b[LAND_ROWS, LAND_COLS])))


def test_mp4_has_the_frames_it_reports_and_shows_the_spool_move(sine_run, tmp_path):
    path = tmp_path / "sine.mp4"
    slow = 15.0   # 1/(30*15) s of valve time per frame: 9 frames per 50 Hz period
    info = render.render_video(sine_run, path, fps=30, slow_motion=slow, width=WIDTH, height=HEIGHT)
    expected = math.floor(0.04 * 30 * slow) + 1
    assert expected == 19
    assert info.startswith(f"{expected} frames, 30 fps")
    assert "slow motion x15" in info
    frames = _frames(path)
    assert frames.shape == (expected, HEIGHT, WIDTH, 3)
    per_period = round(30 * slow / FREQUENCY_HZ)
    # frames one period apart in the steady second period: the same picture (codec noise only)
    same = _land_difference(frames[per_period], frames[2 * per_period])
    # 24.4 ms (near the crest) against 33.3 ms (near the trough): the spool has moved
    moved = _land_difference(frames[11], frames[15])
    assert moved > 5.0
    assert same < 0.1 * moved


def test_gif_has_the_frames_it_reports(sine_run, tmp_path):
    path = tmp_path / "sine.gif"
    info = render.render_video(sine_run, path, fps=20, slow_motion=5, width=160, height=90)
    n = math.floor(0.04 * 20 * 5) + 1
    assert info.startswith(f"{n} frames, 20 fps")
    assert _frames(path).shape[0] == n


def _supply_hole_centroid(png):
    """(row, column) of hole A's red pixels on the land."""
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)[LAND_ROWS, LAND_COLS]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    rows, cols = np.nonzero((r > 120) & (r > 1.6 * g) & (r > 1.6 * b))
    assert len(rows) > 50, "hole A is not in the picture"
    return rows.mean(), cols.mean()


def test_still_frames_show_slide_along_x_and_rotation_about_x(sine_run, tmp_path):
    crest, trough = tmp_path / "crest.png", tmp_path / "trough.png"
    render.render_frame(sine_run, 0.025, crest, width=WIDTH, height=HEIGHT)
    index = int(np.argmin(np.abs(sine_run.t - 0.035)))
    render.render_frame(sine_run, index, trough, width=WIDTH, height=HEIGHT)
    assert render.state_at(sine_run, 0.025).x > 150e-6 and sine_run.x_true[index] < -150e-6
    row_c, col_c = _supply_hole_centroid(crest)
    row_t, col_t = _supply_hole_centroid(trough)
    # x > 0 moves the spool to the right of the picture (+x, camera on the hole side, -y)
    assert col_c - col_t > 30
    # theta > 0 about +x turns the hole (on the -y side) downwards (-z)
    assert row_c - row_t > 15


def test_snapshot_strip_is_panels_side_by_side(sine_run, tmp_path):
    path = tmp_path / "strip.png"
    info = render.render_snapshot_strip(sine_run, [0.025, 0.03, 0.035], path,
                                        panel_width=200, panel_height=150)
    assert info.startswith("3 snapshots")
    width, height = Image.open(path).size
    assert width == 600 and height > 150


def test_automatic_scales_make_the_motion_visible(sine_run):
    scales = render.motion_scales(sine_run)
    shown_mm = 1e3 * scales.axial * np.max(np.abs(sine_run.x_true))
    assert 2.8 < shown_mm < 3.2     # about 3 mm (factor rounded to two digits)
    assert scales.rotation == scales.axial   # the drawn helix keeps its true lead
    assert math.degrees(scales.rotation * np.max(np.abs(sine_run.theta_true))) < 40
    assert render.motion_scales(sine_run, axial_scale=10) == render.MotionScales(10, 10)
    assert render.motion_scales(sine_run, 10, 1) == render.MotionScales(10, 1)


def test_automatic_slow_motion_gives_about_twelve_frames_per_period(sine_run):
    assert render.fastest_motion_frequency(sine_run) == pytest.approx(FREQUENCY_HZ, rel=0.2)
    fast = simulate(Run(Sine(0.25 * PAPER.full_stroke, 200.0), 0.02))
    for result, f in ((sine_run, FREQUENCY_HZ), (fast, 200.0)):
        frames_per_period = 30 * render.slow_motion_factor(result, 30) / f
        assert 10 <= frames_per_period <= 16


def test_frame_times_cover_the_run():
    t = render.frame_times(0.04, 30, 15)
    assert len(t) == 19 and t[0] == 0 and t[-1] == pytest.approx(0.04)
    assert np.allclose(np.diff(t), 1 / 450)


def test_unknown_video_suffix_is_named(sine_run, tmp_path):
    with pytest.raises(Valve2dError, match=r"has suffix '\.avi': use \.mp4 or \.gif"):
        render.render_video(sine_run, tmp_path / "out.avi")
    with pytest.raises(Valve2dError, match=r"suffix '\(none\)'"):
        render.render_video(sine_run, tmp_path / "out")


def test_unwritable_path_is_one_line(sine_run, tmp_path):
    with pytest.raises(Valve2dError, match=r"^video .*missing/v\.mp4: folder "
                                           r".*missing does not exist$"):
        render.render_video(sine_run, tmp_path / "missing" / "v.mp4")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    with pytest.raises(Valve2dError, match=r"a_file is not a folder$"):
        render.render_frame(sine_run, 0.01, blocker / "f.png")


def test_bad_frame_time_and_camera(sine_run, tmp_path):
    with pytest.raises(Valve2dError, match=r"time 0\.5 s is outside the run \(0 to 0\.04 s\)"):
        render.render_frame(sine_run, 0.5, tmp_path / "f.png")
    with pytest.raises(Valve2dError, match=r"unknown camera 'top' \(scene\.xml has: side, land, close\)"):
        render.render_frame(sine_run, 0.01, tmp_path / "f.png", camera="top", width=64, height=64)


def test_egl_failure_falls_back_to_osmesa_and_says_so(sine_run, tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setenv("PYOPENGL_PLATFORM", "egl")
    real = render._gl_context_class

    def egl_broken(backend):
        if backend == "egl":
            raise ImportError("libEGL.so.1: cannot open shared object file")
        return real("egl")   # stands in for OSMesa, which this machine may lack

    monkeypatch.setattr(render, "_gl_context_class", egl_broken)
    info = render.render_frame(sine_run, 0.01, tmp_path / "f.png", width=64, height=64)
    assert info.endswith("; EGL failed: egl (libEGL.so.1: cannot open shared object file); "
                         "rendered with OSMesa")

    def all_broken(backend):
        raise ImportError(f"no {backend}")

    monkeypatch.setattr(render, "_gl_context_class", all_broken)
    with pytest.raises(Valve2dError, match=r"^cannot render off-screen: egl \(no egl\); "
                                           r"osmesa \(no osmesa\)"):
        render.render_frame(sine_run, 0.01, tmp_path / "g.png", width=64, height=64)


def test_headless_cli_order_of_imports_still_renders(tmp_path):
    """The CLI imports MuJoCo (no MUJOCO_GL, no DISPLAY) before the renderer: EGL is chosen anyway."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")}
    script = (
        "import mujoco\n"
        "from valve2d import PAPER, Run, Step, simulate\n"
        "r = simulate(Run(Step(0.25 * PAPER.full_stroke), 0.005))\n"
        "from valve2d.sim.render import render_frame\n"
        f"print(render_frame(r, 0.004, {str(tmp_path / 'h.png')!r}, width=64, height=64))\n")
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("frame at t = 4.000 ms")
    assert Image.open(tmp_path / "h.png").size == (64, 64)
