"""Off-screen pictures of the valve's motion: videos, still frames, snapshot strips.

The recorded trajectory of a `SimulationResult` (spool rotation theta, spool
displacement x, rotor angle theta_r) is written into the scene model's qpos
frame by frame, and MuJoCo renders it off-screen (EGL when there is no display,
OSMesa if EGL fails). The real motion is far too small and too fast to see, so
the picture is magnified and slowed down, and every frame says by how much:

- magnification: x is a fraction of a millimetre on a 20 mm land. The axial
  motion is scaled so that the largest excursion is about 3 mm on screen, and
  the rotation by the same factor. The sleeve's groove is drawn at its true
  lead R*tan(beta), so equal scales keep the holes riding on the groove exactly
  as the servo screw x_ref = R*tan(beta)*theta (docs/physics.md section 1) makes them;
  the factor is lowered if the shown rotation would pass 40 deg.
- slow motion: the valve moves at 50-300 Hz. Valve time is dilated so that
  the fastest motion of the run gets about 12 frames per period.

Each frame carries the valve time, theta [deg], x [um], both factors and a strip
chart of x and R*tan(beta)*theta over the whole run with a cursor at the frame.
"""
from __future__ import annotations

import math
import os
import sys


def _prefer_headless_gl() -> None:
    """Choose EGL when nothing can show a window (MuJoCo reads MUJOCO_GL at import)."""
    if (sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ
            and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY")):
        os.environ["MUJOCO_GL"] = "egl"


_prefer_headless_gl()

import importlib  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from .errors import Valve2dError  # noqa: E402
from .io import check_output_file, commit, stage  # noqa: E402
from .model import build_model  # noqa: E402

__all__ = ["MotionScales", "ValveState", "motion_scales", "fastest_motion_frequency", "slow_motion_factor",
           "frame_times", "state_at", "render_video", "render_frame", "render_snapshot_strip", "check_video_path",
           "VIDEO_SUFFIXES"]

VIDEO_SUFFIXES = (".mp4", ".gif")
DEFAULT_WIDTH_PX = 960
DEFAULT_HEIGHT_PX = 540
_TARGET_EXCURSION_M = 3e-3              # largest shown axial excursion
_MAX_SHOWN_ROTATION_RAD = math.radians(40.0)   # the groove is drawn over +-60 deg
_FRAMES_PER_PERIOD = 12                 # of the fastest motion, automatic slow motion
_MAX_AUTO_FRAMES = 900                  # 30 s at 30 fps: automatic slow motion stops there
_MAX_PIXELS = 4096

# the free camera: looking at the spool land from the hole side (-y), a little from above
_CAMERA_LOOKAT_M = (-2.5e-3, 0.0, -0.6e-3)
_CAMERA_DISTANCE_M = 0.028
_CAMERA_AZIMUTH_DEG = 90.0
_CAMERA_ELEVATION_DEG = -8.0
_HEADLIGHT_DIFFUSE = (0.3, 0.3, 0.3)
_HEADLIGHT_AMBIENT = (0.2, 0.2, 0.2)
_WHITE = (255, 255, 255)          # overlay colours
_CURSOR = (255, 60, 60)
_X_TRACE = (255, 255, 255)
_REF_TRACE = (240, 190, 30)
_AXIS = (120, 120, 120)
_LABEL = (200, 200, 200)
_JOINTS = ("rotor", "spool_rotation", "spool_slide")


# --------------------------------------------------------------------------- scales

@dataclass(frozen=True)
class MotionScales:
    """Magnification of the shown motion (1 = true size)."""

    axial: float      # shown x / true x
    rotation: float   # shown theta / true theta (also applied to the rotor)


def _two_digits(value: float) -> float:
    """Round to two significant digits, so that factors read x16, x220, x3.4."""
    return float(f"{value:.2g}")


def motion_scales(result, axial_scale: float | None = None,
                  rotation_scale: float | None = None) -> MotionScales:
    """Automatic magnification of the spool's motion.

    Axial: the largest |x| becomes about 3 mm on screen (never shrunk below true
    size). Rotation: the same factor, so that the drawn helix (true lead
    R*tan(beta)) still relates the holes to the groove, lowered if the largest
    shown rotation would pass 40 deg. A factor given by the caller wins.
    """
    for name, value in (("axial_scale", axial_scale), ("rotation_scale", rotation_scale)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise Valve2dError(f"{name} = {value} must be a positive number")
    x_max = float(np.max(np.abs(result.x_true)))
    theta_max = float(np.max(np.abs(np.concatenate([result.theta_true, result.rotor_angle]))))
    auto = _TARGET_EXCURSION_M / x_max if x_max > 0 else 1.0
    if theta_max > 0:
        auto = min(auto, _MAX_SHOWN_ROTATION_RAD / theta_max)
    auto = max(1.0, _two_digits(auto))
    axial = float(axial_scale) if axial_scale is not None else auto
    if rotation_scale is not None:
        rotation = float(rotation_scale)
    elif axial_scale is not None:
        rotation = axial
    else:
        rotation = auto
    return MotionScales(axial, rotation)


def fastest_motion_frequency(result) -> float:
    """Frequency [Hz] of the fastest spool motion: max|x'| / (2 pi * half range of x).

    For x = A sin(2 pi f t) this is f; for a chirp, the top frequency the spool
    still follows; for a step, 1/pi of the inverse rise time. x is first
    averaged over one controller period T so that PWM ripple does not count.
    Returns 1/duration for a spool that does not move.
    """
    t, x = result.t, result.x_true
    duration = float(t[-1] - t[0])
    half_range = 0.5 * float(np.ptp(x))
    if half_range <= 0 or len(t) < 3 or duration <= 0:
        return 1.0 / duration if duration > 0 else 1.0
    window = max(1, int(round(result.run.params.T / result.dt)))
    if 2 * window < len(x):
        x = np.convolve(x, np.ones(window) / window, mode="valid")
        t = t[(window - 1) // 2: (window - 1) // 2 + len(x)]
    speed = float(np.max(np.abs(np.gradient(x, t))))
    return max(speed / (2 * math.pi * half_range), 1.0 / duration)


def slow_motion_factor(result, fps: float) -> float:
    """Automatic slow motion: about 12 frames per period of the fastest motion.

    The factor is at least 1 (never faster than real time), and it is lowered
    so that the video stays within 900 frames (30 s at 30 fps): a long fast run
    is then shown with fewer frames per period (`render_video` says so).
    """
    return _automatic_slow_motion(result, fps)[0]


def _automatic_slow_motion(result, fps: float) -> tuple[float, bool]:
    duration = float(result.t[-1] - result.t[0])
    wanted = max(1.0, _two_digits(_FRAMES_PER_PERIOD * fastest_motion_frequency(result) / fps))
    slow = wanted
    while slow > 1.0 and math.floor(duration * fps * slow + 1e-9) + 1 > _MAX_AUTO_FRAMES:
        slow = max(1.0, _two_digits(min(slow * 0.95, (_MAX_AUTO_FRAMES - 1) / (duration * fps))))
    return slow, slow < wanted


def frame_times(duration: float, fps: float, slow_motion: float) -> np.ndarray:
    """Valve times [s] of the frames: one every 1/(fps*slow_motion) s, from 0 to `duration`."""
    n = int(math.floor(duration * fps * slow_motion + 1e-9)) + 1
    return np.arange(n) / (fps * slow_motion)


# --------------------------------------------------------------------------- GL backend

def _gl_context_class(backend: str):
    return importlib.import_module(f"mujoco.{backend}").GLContext


def _open_renderer(model, height: int, width: int):
    """A mujoco.Renderer on the wanted GL backend; EGL falls back to OSMesa.

    MuJoCo picks its GL context class when it is first imported; when that
    happened before MUJOCO_GL was set (the CLI imports the simulator first), the
    class is swapped here for the one MUJOCO_GL asks for.
    Returns (renderer, note): note is "" or says that EGL failed.
    """
    from mujoco.rendering.classic import gl_context

    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    order = {"egl": ["egl", "osmesa"], "osmesa": ["osmesa"]}.get(wanted, [None])
    failures = []
    for backend in order:
        try:
            if backend == "osmesa" and os.environ.get("PYOPENGL_PLATFORM", "").lower() == "egl":
                os.environ["PYOPENGL_PLATFORM"] = "osmesa"   # set by the failed EGL import
            if backend is not None:
                gl_context.GLContext = _gl_context_class(backend)
            renderer = mujoco.Renderer(model, height, width)
        except Exception as err:  # noqa: BLE001 - any GL failure: try the next backend
            text = " ".join(str(err).split()) or type(err).__name__
            failures.append(f"{backend or 'display'} ({text[:160]})")
            continue
        note = f"EGL failed: {failures[0]}; rendered with OSMesa" if failures else ""
        return renderer, note
    raise Valve2dError("cannot render off-screen: " + "; ".join(failures)
                       + " (install the EGL or OSMesa libraries, or set MUJOCO_GL)")


# --------------------------------------------------------------------------- the scene

@dataclass(frozen=True)
class ValveState:
    """The valve at one instant, true (not measured) values."""

    t: float            # [s]
    theta: float        # spool rotation [rad]
    x: float            # spool displacement [m]
    rotor_angle: float  # [rad]


def state_at(result, t: float) -> ValveState:
    """The recorded trajectory linearly interpolated at valve time t [s]."""
    return ValveState(float(t), float(np.interp(t, result.t, result.theta_true)),
                      float(np.interp(t, result.t, result.x_true)),
                      float(np.interp(t, result.t, result.rotor_angle)))


class _ValveScene:
    """The scene model posed from the trajectory, rendered off-screen."""

    def __init__(self, result, width: int, height: int, camera: str | None):
        run = result.run
        model, _ = build_model(run.params, run.effects, run.experiment, dt=run.dt, scene=True)
        self.model = model.__copy__()           # its visual options are changed below
        m = self.model
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, height)
        # without shadows (see render) scene.xml's lights wash the steel out to white
        m.vis.headlight.diffuse[:] = _HEADLIGHT_DIFFUSE
        m.vis.headlight.ambient[:] = _HEADLIGHT_AMBIENT
        self.data = mujoco.MjData(m)
        self.qpos = {j: m.joint(j).qposadr[0] for j in _JOINTS}
        self.renderer, self.note = _open_renderer(m, height, width)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[0] = 0            # hide the floor: the valve floats in the sky box
        if camera is None:
            self.camera = mujoco.MjvCamera()
            self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            self.camera.lookat[:] = _CAMERA_LOOKAT_M
            # the framing is set for 16:9; a narrower picture steps back to keep the land whole
            self.camera.distance = _CAMERA_DISTANCE_M * max(1.0, (16 / 9) / (width / height))
            self.camera.azimuth = _CAMERA_AZIMUTH_DEG
            self.camera.elevation = _CAMERA_ELEVATION_DEG
        else:
            names = [m.camera(i).name for i in range(m.ncam)]
            if camera not in names:
                self.close()
                raise Valve2dError(f"unknown camera '{camera}' (scene.xml has: {', '.join(names)})")
            self.camera = camera

    def legend_colours(self) -> dict[str, tuple[int, int, int]]:
        def rgb(material):
            return tuple(int(round(255 * c)) for c in self.model.material(material).rgba[:3])
        return {"hole A (supply)": rgb("supply"), "hole B (tank)": rgb("tank"),
                "sleeve groove": rgb("groove"), "index mark": rgb("mark")}

    def render(self, state: ValveState, scales: MotionScales) -> np.ndarray:
        q = self.data.qpos
        q[self.qpos["rotor"]] = scales.rotation * state.rotor_angle
        q[self.qpos["spool_rotation"]] = scales.rotation * state.theta
        q[self.qpos["spool_slide"]] = scales.axial * state.x
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=self.option)
        # shadows fall on the hidden floor only, and cost two thirds of a software-GL frame
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------- overlay

def _font(size: int):
    import matplotlib

    path = os.path.join(matplotlib.get_data_path(), "fonts", "ttf", "DejaVuSans.ttf")
    try:
        return ImageFont.truetype(path, size)
    except OSError:
        return ImageFont.load_default(size)


def _scale_text(scales: MotionScales) -> str:
    if scales.axial == scales.rotation:
        return f"motion shown x{scales.axial:g} (axial and rotation)"
    return f"axial motion shown x{scales.axial:g}, rotation x{scales.rotation:g}"


def _run_title(result) -> str:
    run = result.run
    what = run.label or ("imposed spool rotation" if run.experiment == "valve" else "digital run")
    return f"{what} ({run.experiment} experiment)"


def _panel(draw, xy, lines, font, colours=None, pad=6):
    """Text lines in a translucent dark box at xy (top-left corner); returns its height."""
    x0, y0 = xy
    spacing = int(font.size * 1.3)
    width = max(draw.textlength(s, font=font) for s in lines) + (font.size + 6 if colours else 0)
    draw.rectangle([x0, y0, x0 + width + 2 * pad, y0 + spacing * len(lines) + 2 * pad],
                   fill=(0, 0, 0, 150))
    for i, s in enumerate(lines):
        y = y0 + pad + i * spacing
        tx = x0 + pad
        if colours:
            c = colours[i]
            draw.rectangle([tx, y + 2, tx + font.size - 2, y + font.size], fill=c)
            tx += font.size + 6
        draw.text((tx, y), s, font=font, fill=_WHITE)
    return spacing * len(lines) + 2 * pad


class _StripChart:
    """x and R*tan(beta)*theta over the whole run, with a cursor at the frame's time."""

    def __init__(self, result, box, font):
        self.box, self.font = box, font
        x0, y0, x1, y1 = box
        self.t0, self.t1 = float(result.t[0]), float(result.t[-1])
        x_um = 1e6 * result.x_true
        ref_um = 1e6 * result.run.params.screw_lead * result.theta_true
        self.limit_um = max(float(np.max(np.abs(x_um))), float(np.max(np.abs(ref_um))), 1e-3) * 1.1
        self.layer = Image.new("RGBA", (x1 - x0, y1 - y0), (0, 0, 0, 150))
        draw = ImageDraw.Draw(self.layer)
        w, h = self.layer.size
        self.plot_left, plot_w = int(font.size * 4.2), w - int(font.size * 4.2) - 8
        self.plot_w = plot_w
        top, bottom = font.size + 8, h - 6
        self.rows = (top, bottom)
        draw.line([self.plot_left, (top + bottom) // 2, self.plot_left + plot_w, (top + bottom) // 2],
                  fill=_AXIS)
        for trace, colour in ((ref_um, _REF_TRACE), (x_um, _X_TRACE)):
            self._envelope(draw, result.t, trace, colour)
        lim = f"{self.limit_um:.3g}"
        draw.text((4, top - 2), f"+{lim} um", font=font, fill=_LABEL)
        draw.text((4, bottom - font.size - 2), f"-{lim} um", font=font, fill=_LABEL)
        legend = (f"x [um] (white)   R tan(beta) theta [um] (yellow)   "
                  f"0 - {1e3 * (self.t1 - self.t0):.4g} ms")
        draw.text((self.plot_left, 2), legend, font=font, fill=_LABEL)

    def _row(self, value_um):
        top, bottom = self.rows
        return bottom - (value_um + self.limit_um) / (2 * self.limit_um) * (bottom - top)

    def _column(self, t):
        return self.plot_left + (t - self.t0) / max(self.t1 - self.t0, 1e-12) * self.plot_w

    def _envelope(self, draw, t, values, colour):
        """One vertical min-max bar per pixel column: no aliasing of fast motion."""
        cols = np.clip(self._column(t).astype(int), self.plot_left, self.plot_left + self.plot_w)
        edges = np.flatnonzero(np.diff(cols)) + 1
        starts = np.concatenate([[0], edges])
        lo = np.minimum.reduceat(values, starts)
        hi = np.maximum.reduceat(values, starts)
        previous = None
        for c, a, b in zip(cols[starts], lo, hi):
            ya, yb = self._row(a), self._row(b)
            draw.line([c, yb, c, ya], fill=colour, width=1)
            if previous is not None:
                draw.line([previous, (c, 0.5 * (ya + yb))], fill=colour, width=1)
            previous = (c, 0.5 * (ya + yb))

    def draw(self, image, t):
        layer = self.layer.copy()
        c = self._column(t)
        ImageDraw.Draw(layer).line([c, self.rows[0], c, self.rows[1]], fill=_CURSOR, width=2)
        image.alpha_composite(layer, (self.box[0], self.box[1]))


class _Overlay:
    """Everything written on a frame; built once per video."""

    def __init__(self, result, scene: _ValveScene, scales: MotionScales, width: int, height: int,
                 slow_motion: float | None, fps: float | None, chart: bool = True):
        self.scales, self.slow_motion, self.fps = scales, slow_motion, fps
        self.font = _font(max(10, height // 34))
        self.small = _font(max(9, height // 42))
        self.title = _run_title(result)
        self.legend = scene.legend_colours()
        margin = max(4, height // 60)
        self.margin = margin
        self.chart = None
        if chart:
            chart_h = max(60, height // 6)
            self.chart = _StripChart(result, (margin, height - chart_h - margin, width - margin,
                                              height - margin), self.small)

    def colours(self) -> list[tuple[int, int, int]]:
        """The exact colours drawn on top of the scene."""
        return [_WHITE, _CURSOR, _X_TRACE, _REF_TRACE, _AXIS, _LABEL, *self.legend.values()]

    def apply(self, frame: np.ndarray, state: ValveState) -> np.ndarray:
        image = Image.fromarray(frame).convert("RGBA")
        layer = Image.new("RGBA", image.size, (0, 0, 0, 0))
        draw = ImageDraw.Draw(layer)
        lines = [f"t = {1e3 * state.t:7.2f} ms (valve time)",
                 f"theta = {math.degrees(state.theta):+.3f} deg    x = {1e6 * state.x:+.1f} um",
                 _scale_text(self.scales)]
        if self.slow_motion is not None:
            lines.append(f"slow motion x{self.slow_motion:g} ({self.fps:g} fps)")
        _panel(draw, (self.margin, self.margin), lines, self.font)
        names = list(self.legend)
        right = [self.title] + names
        colours = [None] + [self.legend[n] for n in names]
        w = max(draw.textlength(s, font=self.small) for s in right) + self.small.size + 18
        x0 = image.size[0] - self.margin - w
        spacing = int(self.small.size * 1.3)
        draw.rectangle([x0, self.margin, x0 + w, self.margin + spacing * len(right) + 12],
                       fill=(0, 0, 0, 150))
        for i, (s, c) in enumerate(zip(right, colours)):
            y = self.margin + 6 + i * spacing
            tx = x0 + 6
            if c is not None:
                draw.rectangle([tx, y + 2, tx + self.small.size - 2, y + self.small.size], fill=c)
                tx += self.small.size + 6
            draw.text((tx, y), s, font=self.small, fill=_WHITE)
        image.alpha_composite(layer)
        if self.chart is not None:
            self.chart.draw(image, state.t)
        return np.asarray(image.convert("RGB"))


# --------------------------------------------------------------------------- output

def _check_size(width, height, even: bool) -> tuple[int, int]:
    for name, value in (("width", width), ("height", height)):
        if not (isinstance(value, (int, np.integer)) and 16 <= value <= _MAX_PIXELS):
            raise Valve2dError(f"{name} = {value} px must be an integer from 16 to {_MAX_PIXELS}")
    width, height = int(width), int(height)
    if even:   # libx264 with yuv420p needs even dimensions
        width, height = width + width % 2, height + height % 2
    return width, height


def check_video_path(path) -> Path:
    """Refuse, before any work, a video path that could not be written (suffix, folder)."""
    path = Path(path)
    _video_suffix(path)
    return check_output_file(path, "video")


def _video_suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise Valve2dError(f"video file {path} has suffix '{path.suffix or '(none)'}': "
                           f"use {' or '.join(VIDEO_SUFFIXES)}")
    return suffix


class _Mp4Writer:
    def __init__(self, path: Path, width: int, height: int, fps: float):
        import imageio_ffmpeg

        self.gen = imageio_ffmpeg.write_frames(
            str(path), (width, height), fps=fps, codec="libx264", pix_fmt_out="yuv420p",
            macro_block_size=1, quality=8, ffmpeg_log_level="error")
        self.gen.send(None)

    def add(self, frame: np.ndarray) -> None:
        self.gen.send(np.ascontiguousarray(frame))

    def close(self) -> None:
        self.gen.close()


class _GifWriter:
    """GIF via imageio (Pillow), frames held in memory (one byte per pixel) until close.

    Each frame gets its own palette: 256 - len(overlay colours) adaptive colours
    plus the overlay's exact colours, so that small marks (the chart cursor, the
    legend) keep their colour instead of being merged away by the quantizer.
    """

    def __init__(self, path: Path, fps: float, overlay_colours):
        import imageio.v3 as iio

        self.file = iio.imopen(path, "w", plugin="pillow", extension=".gif")
        self.duration_ms = 1000.0 / fps
        self.fixed = [c for rgb in dict.fromkeys(overlay_colours) for c in rgb]

    def add(self, frame: np.ndarray) -> None:
        image = Image.fromarray(frame)
        n_adaptive = 256 - len(self.fixed) // 3
        adaptive = image.quantize(n_adaptive, method=Image.Quantize.MEDIANCUT)
        palette = Image.new("P", (1, 1))
        palette.putpalette(adaptive.getpalette()[:3 * n_adaptive] + self.fixed)
        frame = np.asarray(image.quantize(palette=palette, dither=Image.Dither.NONE).convert("RGB"))
        self.file.write(frame, is_batch=False, bits=8, duration=self.duration_ms, loop=0)

    def close(self) -> None:
        self.file.close()


def _fmt_duration(seconds: float) -> str:
    return f"{1e3 * seconds:.3g} ms" if seconds < 1 else f"{seconds:.3g} s"


def render_video(result, path, *, fps: float = 30, slow_motion: float | None = None,
                 axial_scale: float | None = None, rotation_scale: float | None = None,
                 width: int = DEFAULT_WIDTH_PX, height: int = DEFAULT_HEIGHT_PX,
                 camera: str | None = None) -> str:
    """Render the spool's motion of `result` to an .mp4 (libx264) or .gif file.

    Parameters
    ----------
    result : valve2d.sim.simulate.SimulationResult
    path : str or Path
        Output file; the suffix chooses the format (.mp4 or .gif).
    fps : float
        Frames per second of the video.
    slow_motion : float, optional
        Seconds of video per second of valve time; default about 12 frames per
        period of the fastest motion (`slow_motion_factor`).
    axial_scale, rotation_scale : float, optional
        Magnification of x and theta on screen; default from `motion_scales`.
    width, height : int
        Frame size in pixels (rounded up to even numbers for .mp4).
    camera : str, optional
        A camera of scene.xml (`side`, `close`); default a free camera on the
        spool land from the hole side.

    Returns
    -------
    str
        e.g. "25 frames, 30 fps, motion shown x16 (axial and rotation), slow
        motion x20: 40 ms of valve time shown in 0.833 s".
    """
    path = check_video_path(path)
    suffix = path.suffix.lower()
    if not (math.isfinite(fps) and fps > 0):
        raise Valve2dError(f"fps = {fps} must be a positive number")
    if slow_motion is not None and not (math.isfinite(slow_motion) and slow_motion > 0):
        raise Valve2dError(f"slow_motion = {slow_motion} must be a positive number")
    width, height = _check_size(width, height, even=(suffix == ".mp4"))
    duration = float(result.t[-1] - result.t[0])
    if slow_motion is not None:
        slow, capped = float(slow_motion), False
    else:
        slow, capped = _automatic_slow_motion(result, fps)
    scales = motion_scales(result, axial_scale, rotation_scale)
    times = result.t[0] + frame_times(duration, fps, slow)

    with _ValveScene(result, width, height, camera) as scene:
        overlay = _Overlay(result, scene, scales, width, height, slow, fps)

        def write(tmp):
            writer = (_Mp4Writer(tmp, width, height, fps) if suffix == ".mp4"
                      else _GifWriter(tmp, fps, overlay.colours()))
            try:
                for t in times:
                    state = state_at(result, t)
                    writer.add(overlay.apply(scene.render(state, scales), state))
            finally:
                writer.close()

        commit(stage(path, write))          # atomic: an interrupted render leaves the old video
        note = scene.note
    info = (f"{len(times)} frames, {fps:g} fps, {_scale_text(scales)}, slow motion x{slow:g}: "
            f"{_fmt_duration(duration)} of valve time shown in {_fmt_duration(len(times) / fps)}")
    if capped:
        f = fastest_motion_frequency(result)
        info += (f" (limited to {_MAX_AUTO_FRAMES} frames: {fps * slow / f:.2g} frames per period "
                 f"of the fastest motion, {f:.3g} Hz; pass slow_motion for more)")
    return f"{info}; {note}" if note else info


def _time_of(result, index_or_time) -> float:
    if isinstance(index_or_time, (bool, np.bool_)):
        raise Valve2dError(f"frame index or time {index_or_time!r} must be an int or a float")
    if isinstance(index_or_time, (int, np.integer)):
        n = len(result.t)
        if not -n <= index_or_time < n:
            raise Valve2dError(f"sample index {index_or_time} is outside the run (0 to {n - 1})")
        return float(result.t[index_or_time])
    t = float(index_or_time)
    if not (math.isfinite(t) and result.t[0] <= t <= result.t[-1]):
        raise Valve2dError(f"time {t:g} s is outside the run (0 to {result.t[-1]:g} s)")
    return t


def _save_png(image: np.ndarray, path: Path) -> None:
    commit(stage(path, lambda tmp: Image.fromarray(image).save(tmp, format="PNG")))


def render_frame(result, index_or_time, path_png, *, axial_scale: float | None = None,
                 rotation_scale: float | None = None, width: int = DEFAULT_WIDTH_PX,
                 height: int = DEFAULT_HEIGHT_PX, camera: str | None = None) -> str:
    """Render one instant of `result` to a PNG, with the same overlay as the video.

    `index_or_time`: an int is a sample index of `result.t`, a float a valve
    time in seconds. The magnification is that of the whole run
    (`motion_scales`), so a still and the video agree. Returns a short info string.
    """
    path = check_output_file(path_png, "picture")
    width, height = _check_size(width, height, even=False)
    t = _time_of(result, index_or_time)
    scales = motion_scales(result, axial_scale, rotation_scale)
    state = state_at(result, t)
    with _ValveScene(result, width, height, camera) as scene:
        overlay = _Overlay(result, scene, scales, width, height, None, None)
        image = overlay.apply(scene.render(state, scales), state)
        note = scene.note
    _save_png(image, path)
    info = f"frame at t = {1e3 * t:.3f} ms, {_scale_text(scales)}"
    return f"{info}; {note}" if note else info


def render_snapshot_strip(result, times, path_png, *, axial_scale: float | None = None,
                          rotation_scale: float | None = None, panel_width: int = 420,
                          panel_height: int = 300, camera: str | None = None) -> str:
    """Frames at several valve times [s] side by side in one PNG.

    Each panel is labelled with its t, theta and x; the common magnification is
    written in a band above the panels. Returns a short info string.
    """
    path = check_output_file(path_png, "picture")
    panel_width, panel_height = _check_size(panel_width, panel_height, even=False)
    times = [_time_of(result, float(t)) for t in np.atleast_1d(np.asarray(times, dtype=float))]
    if not times:
        raise Valve2dError("snapshot strip needs at least one time")
    scales = motion_scales(result, axial_scale, rotation_scale)
    font = _font(max(10, panel_height // 22))
    band = int(font.size * 1.3 * 2 + 12)
    strip = Image.new("RGB", (panel_width * len(times), panel_height + band), (20, 24, 32))
    with _ValveScene(result, panel_width, panel_height, camera) as scene:
        for k, t in enumerate(times):
            state = state_at(result, t)
            panel = Image.fromarray(scene.render(state, scales)).convert("RGBA")
            layer = Image.new("RGBA", panel.size, (0, 0, 0, 0))
            _panel(ImageDraw.Draw(layer), (4, 4), [f"t = {1e3 * t:.2f} ms",
                                                   f"theta = {math.degrees(state.theta):+.3f} deg",
                                                   f"x = {1e6 * state.x:+.1f} um"], font)
            panel.alpha_composite(layer)
            strip.paste(panel.convert("RGB"), (k * panel_width, band))
        note = scene.note
    draw = ImageDraw.Draw(strip)
    draw.text((8, 4), _run_title(result), font=font, fill=(255, 255, 255))
    draw.text((8, 6 + int(font.size * 1.3)), _scale_text(scales), font=font, fill=(255, 255, 255))
    _save_png(np.asarray(strip), path)
    info = f"{len(times)} snapshots, {_scale_text(scales)}"
    return f"{info}; {note}" if note else info
