"""Animation of one run: the arm in the plane, frame by frame, written as GIF or MP4.

The drawing is the model's own geometry: the beam is :meth:`ArmModel.beam_position`
(the link model's kinematics: the elastica's exact integral of its tangent, or the
deflection and, for the stiffened models, foreshortening) and ends exactly at
:meth:`ArmModel.tip_position`.  The recorded states are interpolated linearly to the frame
times.  The model is an argument: this module reads no settings and builds nothing
(rebuilding the model from a run's ``settings.toml`` is the caller's job, above this layer).

Speed comes from updating artists in place on a background drawn once: each frame
restores the background and draws only the moving artists (blitting on the Agg canvas),
instead of redrawing axes, ticks and labels.  GIF frames share one palette, so Pillow
stores each frame as its change from the last one.
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from ..errors import ConfigError, FlexarmError
from .files import atomic_path

__all__ = ["ArmAnimation", "AnimationInfo", "animate", "check_options", "frame_count", "FORMATS",
           "FPS_RANGE", "SPEED_RANGE", "EXAGGERATE_RANGE", "MAX_FRAMES"]

#: allowed frames per second: GIF frame delays are whole hundredths of a second, and
#: browsers play delays under 0.02 s at 0.1 s instead
FPS_RANGE = (1.0, 50.0)
#: simulated seconds per second of playback
SPEED_RANGE = (0.01, 100.0)
#: factor on the drawn modal amplitudes (1: the deflection as simulated)
EXAGGERATE_RANGE = (0.0, 100.0)
#: Pillow keeps every GIF frame in memory until it writes the file (0.4 MB each at the
#: 800 x 480 frame size); MP4 frames are streamed to ffmpeg
MAX_FRAMES = {"gif": 1500, "mp4": 30000}
FORMATS = ("gif", "mp4")

SIZE_PX = (800, 480)   # both multiples of 16, as H.264 encoders prefer
DPI = 100
N_STATIONS = 41        # beam points drawn
TRACE_PLAYBACK_S = 0.5  # the tip trace spans this much playback time
TRACE_POINTS = 50
PANEL_BINS = 120       # min/max pairs per inset curve: one per 2 of its ~230 pixel columns


def _envelope(t, y, bins):
    """(t, y) cut to the min and the max of each of ``bins`` runs of samples, in time order.

    The inset panels are some 230 pixels wide. Drawing all 5000 samples a frame cost more
    than the arm itself, and a plain decimation would alias the torque, which can
    alternate from sample to sample; the envelope keeps every extreme. Fewer bins than
    pixel columns, because Agg's cost for a zigzag that overlaps itself grows faster than
    its length (a chattering torque: 7.9 ms a frame at 300 bins, 2.3 ms at 120).
    """
    n = len(t)
    k = int(np.ceil(n / bins))
    if k <= 2:
        return t, y
    m = (n // k) * k
    tb, yb = t[:m].reshape(-1, k), y[:m].reshape(-1, k)
    r = np.arange(tb.shape[0])
    lo, hi = yb.argmin(axis=1), yb.argmax(axis=1)
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    tt = np.column_stack([tb[r, first], tb[r, second]]).ravel()
    yy = np.column_stack([yb[r, first], yb[r, second]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


@dataclass
class AnimationInfo:
    """What :func:`animate` wrote."""

    path: Path
    frames: int
    fps: float
    speed: float
    duration_s: float
    render_s: float


def _in_range(name, value, lo, hi, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {value!r} is not a number; allowed {lo:g} to {hi:g} "
                          f"({unit})") from None
    if not np.isfinite(v) or not lo <= v <= hi:
        raise ConfigError(f"{name} = {value!r} is out of range: allowed {lo:g} to {hi:g} "
                          f"({unit})")
    return v


def _format_of(path) -> str:
    fmt = Path(path).suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise ConfigError(f"--out {str(path)!r}: the file must end in .gif or .mp4")
    return fmt


def check_options(path, fps=25.0, speed=1.0, exaggerate=1.0):
    """Validated (format, fps, speed, exaggerate); a ConfigError names the bad option."""
    fmt = _format_of(path)
    fps = _in_range("--fps", fps, *FPS_RANGE, "frames per second")
    speed = _in_range("--speed", speed, *SPEED_RANGE, "simulated seconds per second")
    exaggerate = _in_range("--exaggerate", exaggerate, *EXAGGERATE_RANGE,
                           "factor on the drawn deflection")
    return fmt, fps, speed, exaggerate


def frame_count(t, fps, speed) -> int:
    """Frames of an animation of the record times ``t``: duration x fps / speed."""
    t = np.asarray(t, float)
    return _frame_count(float(t[-1] - t[0]) if t.size else 0.0, fps, speed)


def _check_frames(n, fps, speed, duration, fmt):
    if n > MAX_FRAMES[fmt]:
        raise ConfigError(
            f"--fps {fps:g} and --speed {speed:g} give {n} frames for this {duration:g} s "
            f"run; a {fmt.upper()} may have at most {MAX_FRAMES[fmt]} (lower --fps or raise "
            "--speed)")


def _frame_count(duration, fps, speed) -> int:
    # duration x fps / speed frames, each shown for 1/fps s; the small allowance keeps
    # 5 s x 25 fps at 125 when the recorded span comes out as 4.999999999
    return max(1, int(np.floor(duration * fps / speed + 1e-6)))


class ArmAnimation:
    """The frames of one run and the figure that draws them.

    Parameters
    ----------
    model : ArmModel
        The plant model of the run (its parameters, modes and nonlinearity).
    columns : dict of str to ndarray
        The run's time series, named as in ``timeseries.csv``
        (:meth:`SimulationResult.columns`): ``t``, the state columns of
        :meth:`StateLayout.names`, ``tau_M`` and, with a reference, ``theta_ref`` and
        ``error``.
    fps : float
        Frames per second of the playback.
    speed : float
        Simulated seconds per second of playback; there are
        ``duration x fps / speed`` frames, frame k showing the state at
        ``t_0 + k speed / fps``.
    exaggerate : float
        Factor on the drawn modal amplitudes q (1: as simulated; 0: the rigid arm).
    title : str
        Shown above the arm.
    events : sequence of dict
        The run's payload changes (``time``, ``tip_mass``; the scenario's ``[[events]]``):
        the tip's marker area follows the payload and each change is marked.
    """

    def __init__(self, model, columns: dict, fps: float = 25.0, speed: float = 1.0,
                 exaggerate: float = 1.0, title: str = "", events=()):
        self.model = model
        # payloads caught or released (the run's [[events]]: time, tip_mass): the tip's
        # marker grows or shrinks with the payload, and each event is marked
        self.events = sorted(({"time": float(e["time"]), "tip_mass": float(e["tip_mass"])}
                              for e in events), key=lambda e: e["time"])
        self.fps = _in_range("--fps", fps, *FPS_RANGE, "frames per second")
        self.speed = _in_range("--speed", speed, *SPEED_RANGE, "simulated seconds per second")
        self.exaggerate = _in_range("--exaggerate", exaggerate, *EXAGGERATE_RANGE,
                                    "factor on the drawn deflection")
        self.title = title
        self._read(columns)
        self.n_frames = _frame_count(self.duration, self.fps, self.speed)
        self.times = self.t_rec[0] + np.arange(self.n_frames) * (self.speed / self.fps)
        self._geometry()
        self._figure()

    # --- data -----------------------------------------------------------------------
    def _read(self, columns):
        lay = self.model.layout
        need = ["t", *lay.names(), "tau_M"]
        missing = [k for k in need if k not in columns]
        if missing:
            raise ConfigError(f"the time series has no column {missing[0]!r}; a run of this "
                              f"model (n_modes = {lay.n_modes}) needs " + ", ".join(need))
        t = np.asarray(columns["t"], float)
        if t.ndim != 1 or t.size < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ConfigError("the time series column 't' must be finite and increasing")
        if any(np.shape(columns[k]) != t.shape for k in need):
            raise ConfigError("the time series columns differ in length")
        self.t_rec = t
        self.duration = float(t[-1] - t[0])
        self.x_rec = np.column_stack([np.asarray(columns[k], float) for k in lay.names()])
        self.tau = np.asarray(columns["tau_M"], float)
        self.has_reference = "theta_ref" in columns and "error" in columns
        if self.has_reference:
            self.ref_rec = np.asarray(columns["theta_ref"], float)
            self.err_deg = np.degrees(np.asarray(columns["error"], float))
        else:
            self.ref_rec = None
            self.err_deg = np.degrees(self.x_rec[:, 1])  # the hub angle stands in

    def states_at(self, times) -> np.ndarray:
        """The recorded states interpolated linearly to ``times`` (clipped to the record)."""
        times = np.asarray(times, float)
        flat = times.ravel()
        x = np.column_stack([np.interp(flat, self.t_rec, col) for col in self.x_rec.T])
        return x.reshape(times.shape + (self.x_rec.shape[1],))

    def _drawn(self, x):
        """States as drawn: the modal amplitudes scaled by ``exaggerate``."""
        x = np.array(x, dtype=float)
        x[..., self.model.layout.q] *= self.exaggerate
        return x

    def _geometry(self):
        m = self.model
        L = m.params.length
        self.stations = np.linspace(0.0, L, N_STATIONS)
        xd = self._drawn(self.states_at(self.times))
        self.tip = m.tip_position(xd)                              # (F, 2)
        beam = m.beam_position(xd, self.stations[:-1])             # (F, P - 1, 2)
        # the drawn beam ends at the model's tip itself, not at a copy of it to rounding
        self.beam = np.concatenate([beam, self.tip[:, None, :]], axis=1)
        window = TRACE_PLAYBACK_S * self.speed
        lag = np.linspace(-window, 0.0, TRACE_POINTS)
        tt = np.clip(self.times[:, None] + lag[None, :], self.t_rec[0], None)
        self.trace = m.tip_position(self._drawn(self.states_at(tt)))  # (F, M, 2)
        self.trace[:, -1] = self.tip
        if self.has_reference:
            self.ref = np.interp(self.times, self.t_rec, self.ref_rec)
        # the insets show the record up to the frame: the last sample at or before it
        self.i_rec = np.searchsorted(self.t_rec, self.times + 1e-9 * max(1.0, self.duration),
                                     side="right")
        self.panels = {}
        for name, y in (("err", self.err_deg), ("tau", self.tau)):
            tt, yy = _envelope(self.t_rec, y, PANEL_BINS)
            self.panels[name] = (tt, yy, np.searchsorted(tt, self.t_rec[self.i_rec - 1],
                                                         side="left"))

    # --- figure ---------------------------------------------------------------------
    def _figure(self):
        m = self.model
        L = m.params.length
        w, h = SIZE_PX
        fig = Figure(figsize=(w / DPI, h / DPI), dpi=DPI)
        self.canvas = FigureCanvasAgg(fig)
        self.fig = fig
        # a diverged run's last records can be huge or not finite: the view stays on the arm
        drawn = np.abs(np.concatenate([self.beam.reshape(-1), self.trace.reshape(-1)]))
        drawn = drawn[np.isfinite(drawn)]
        R = 1.08 * min(3.0 * L, max(L, float(drawn.max()) if drawn.size else L))
        ax = fig.add_axes((0.06, 0.08, 0.52, 0.80))
        ax.set_xlim(-R, R)
        ax.set_ylim(-R, R)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25)
        ax.add_patch(Circle((0.0, 0.0), 0.035 * R, color="0.25", zorder=4))
        note = []
        if self.exaggerate != 1.0:
            note.append(f"deflection x{self.exaggerate:g}")
        if self.speed != 1.0:
            note.append(f"speed {self.speed:g}x")
        if note:
            ax.text(0.98, 0.02, ", ".join(note), transform=ax.transAxes, ha="right",
                    va="bottom", fontsize=7, color="0.35")
        model_txt = f"n = {m.n_modes}, model '{m.nonlinearity}', m_p = {m.params.tip_mass:g} kg"
        if self.events:
            model_txt += " at the start"
        fig.text(0.5, 0.985, self.title or "flexarm run", ha="center", va="top", fontsize=9)
        fig.text(0.5, 0.945, model_txt, ha="center", va="top", fontsize=7, color="0.3")

        t0, t1 = self.t_rec[0], self.t_rec[-1]
        ax_e = fig.add_axes((0.68, 0.53, 0.29, 0.33))
        ax_u = fig.add_axes((0.68, 0.11, 0.29, 0.33), sharex=ax_e)
        for a in (ax_e, ax_u):
            a.tick_params(labelsize=7)
            a.grid(alpha=0.3)
            a.set_xlim(t0, t1 if t1 > t0 else t0 + 1.0)
        ax_e.set_ylabel("hub error [deg]" if self.has_reference else "hub angle [deg]",
                        fontsize=8)
        ax_u.set_ylabel(r"$\tau_M$ [N m]", fontsize=8)
        ax_u.set_xlabel("t [s]", fontsize=8)
        ax_e.tick_params(labelbottom=False)
        for a, y in ((ax_e, self.err_deg), (ax_u, self.tau)):
            y = y[np.isfinite(y)]
            lo, hi = (float(y.min()), float(y.max())) if y.size else (-1.0, 1.0)
            pad = 0.08 * (hi - lo) if hi > lo else max(1e-3, 0.1 * abs(hi))
            a.set_ylim(lo - pad, hi + pad)
        for e in self.events:
            for a in (ax_e, ax_u):
                a.axvline(e["time"], color="C3", lw=0.8, ls=":", alpha=0.8)

        # the moving artists; animated=True keeps them out of the background
        arts = {}
        if self.has_reference:
            (arts["ghost"],) = ax.plot([], [], "--", color="0.55", lw=1.2, alpha=0.6,
                                       zorder=2)
        colors = np.zeros((TRACE_POINTS - 1, 4))
        colors[:, :3] = (0.85, 0.37, 0.0)
        colors[:, 3] = np.linspace(0.0, 0.8, TRACE_POINTS - 1)
        arts["trace"] = LineCollection([], colors=colors, linewidths=1.5, zorder=3)
        ax.add_collection(arts["trace"])
        (arts["beam"],) = ax.plot([], [], "-", color="C0", lw=2.5, solid_capstyle="round",
                                  zorder=5)
        (arts["tip"],) = ax.plot([], [], "o", color="C3", ms=8, zorder=6)
        arts["time"] = ax.text(0.03, 0.97, "", transform=ax.transAxes, ha="left", va="top",
                               fontsize=9, family="monospace")
        arts["payload"] = ax.text(0.03, 0.90, "", transform=ax.transAxes, ha="left",
                                  va="top", fontsize=8, color="C3")
        (arts["err"],) = ax_e.plot([], [], color="C0", lw=0.9)
        (arts["tau"],) = ax_u.plot([], [], color="C2", lw=0.8)
        (arts["err_dot"],) = ax_e.plot([], [], "o", color="C0", ms=3)
        (arts["tau_dot"],) = ax_u.plot([], [], "o", color="C2", ms=3)
        for a in arts.values():
            a.set_animated(True)
        self.artists = arts
        self.canvas.draw()
        self._background = self.canvas.copy_from_bbox(fig.bbox)

    def draw(self, i: int) -> dict:
        """Put the artists at frame ``i`` (not yet rendered); returns them by name."""
        a = self.artists
        L = self.model.params.length
        if self.has_reference:
            r = self.ref[i]
            a["ghost"].set_data([0.0, L * np.cos(r)], [0.0, L * np.sin(r)])
        tr = self.trace[i]
        a["trace"].set_segments(np.stack([tr[:-1], tr[1:]], axis=1))
        a["beam"].set_data(self.beam[i, :, 0], self.beam[i, :, 1])
        a["tip"].set_data([self.tip[i, 0]], [self.tip[i, 1]])
        a["time"].set_text(f"t = {self.times[i]:6.2f} s")
        if self.events:
            m0 = self.model.params.tip_mass
            m, text = m0, ""
            for e in self.events:
                if self.times[i] >= e["time"]:
                    verb = "caught" if e["tip_mass"] > m else "released"
                    text = (f"{verb} {abs(e['tip_mass'] - m):g} kg at {e['time']:g} s: "
                            f"m_p = {e['tip_mass']:g} kg")
                    m = e["tip_mass"]
            # the marker's area in proportion to the payload
            a["tip"].set_markersize(8.0 * np.sqrt(m / m0) if m0 > 0 and m > 0 else 8.0)
            a["payload"].set_text(text)
        j = int(self.i_rec[i]) - 1
        tj = self.t_rec[j]
        for name, y in (("err", self.err_deg), ("tau", self.tau)):
            tt, yy, k = self.panels[name]
            k = int(k[i])
            a[name].set_data(np.append(tt[:k], tj), np.append(yy[:k], y[j]))
            a[name + "_dot"].set_data([tj], [y[j]])
        return a

    def render(self, i: int):
        """Frame ``i`` as an RGB :class:`PIL.Image.Image` of ``SIZE_PX``."""
        from PIL import Image

        self.draw(i)
        self.canvas.restore_region(self._background)
        for art in self.artists.values():
            self.fig.draw_artist(art)
        return Image.frombuffer("RGBA", SIZE_PX, self.canvas.buffer_rgba()).convert("RGB")

    # --- writing --------------------------------------------------------------------
    def save(self, path) -> AnimationInfo:
        """Write all frames to ``path`` (.gif with Pillow, .mp4 with ffmpeg), atomically."""
        fmt = _format_of(path)
        _check_frames(self.n_frames, self.fps, self.speed, self.duration, fmt)
        exe = _ffmpeg() if fmt == "mp4" else None  # before any work: is there a writer?
        t0 = time.perf_counter()
        if fmt == "gif":
            self._save_gif(path)
        else:
            self._save_mp4(path, exe)
        return AnimationInfo(Path(path), self.n_frames, self.fps, self.speed, self.duration,
                             time.perf_counter() - t0)

    def gif_durations_ms(self) -> list[int]:
        """Per-frame GIF delays, ms: whole hundredths of a second whose running sum stays
        within 5 ms of k / fps (15 fps alternates 60 and 70 ms rather than playing at
        16.7 fps)."""
        ends = np.round(np.arange(1, self.n_frames + 1) * 100.0 / self.fps)
        return (10 * np.diff(ends, prepend=0.0)).astype(int).tolist()

    def _save_gif(self, path):
        from PIL import Image

        # one palette for all frames, from a few frames spread over the run: a shared
        # palette lets Pillow store each frame as the box that changed
        picks = np.unique(np.linspace(0, self.n_frames - 1, min(6, self.n_frames)).astype(int))
        w, h = SIZE_PX
        sample = Image.new("RGB", (w, h * len(picks)))
        for k, i in enumerate(picks):
            sample.paste(self.render(i), (0, k * h))
        palette = sample.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
        frames = [self.render(i).quantize(palette=palette, dither=Image.Dither.NONE)
                  for i in range(self.n_frames)]
        with atomic_path(path) as tmp:
            frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:],
                           duration=self.gif_durations_ms(), loop=0, optimize=False)

    def _save_mp4(self, path, exe):
        w, h = SIZE_PX
        cmd = [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
               "-s", f"{w}x{h}", "-r", f"{self.fps:g}", "-i", "-", "-an", "-c:v", "libx264",
               "-pix_fmt", "yuv420p", "-f", "mp4"]
        with atomic_path(path) as tmp:
            proc = subprocess.Popen([*cmd, tmp], stdin=subprocess.PIPE,
                                    stderr=subprocess.PIPE)
            try:
                for i in range(self.n_frames):
                    proc.stdin.write(self.render(i).tobytes())
            except BrokenPipeError:
                pass  # ffmpeg stopped early: its own message follows
            except BaseException:
                proc.kill()  # interrupted: no half-encoded file, no ffmpeg left waiting
                raise
            finally:
                with contextlib.suppress(OSError):
                    proc.stdin.close()
                err = proc.stderr.read().decode(errors="replace").strip()
                rc = proc.wait()
            if rc:
                last = err.splitlines()[-1] if err else f"exit code {rc}"
                raise FlexarmError(f"ffmpeg could not write {str(path)!r}: {last}")

    def close(self):
        self.fig.clear()


def _ffmpeg() -> str:
    """The ffmpeg executable: imageio-ffmpeg's (the ``video`` extra), else one on PATH."""
    try:
        import imageio_ffmpeg
    except ImportError:
        exe = None
    else:
        try:
            exe = imageio_ffmpeg.get_ffmpeg_exe()
        except RuntimeError:
            exe = None
    exe = exe or shutil.which("ffmpeg")
    if not exe:
        raise FlexarmError("writing MP4 needs ffmpeg: pip install 'flexarm[video]' "
                           "(imageio-ffmpeg) or put ffmpeg on PATH; a .gif needs neither")
    return exe


def animate(model, columns: dict, path, fps: float = 25.0, speed: float = 1.0,
            exaggerate: float = 1.0, title: str = "", events=()) -> AnimationInfo:
    """Draw a run and write it to ``path`` (.gif or .mp4); see :class:`ArmAnimation`."""
    fmt, fps, speed, _ = check_options(path, fps, speed, exaggerate)
    if "t" in columns and np.size(columns["t"]):
        t = np.asarray(columns["t"], float)  # refuse before drawing anything
        _check_frames(frame_count(t, fps, speed), fps, speed, float(t[-1] - t[0]), fmt)
    t0 = time.perf_counter()
    anim = ArmAnimation(model, columns, fps, speed, exaggerate, title, events)
    try:
        info = anim.save(path)
    finally:
        anim.close()
    info.render_s = time.perf_counter() - t0
    return info
