"""Figures: a run's time series, mode shapes, and comparisons for the report."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..sim import SimulationResult  # noqa: E402
from .files import atomic_path  # noqa: E402

__all__ = ["plot_run", "plot_modes", "plot_compare", "plot_campbell", "plot_bode", "save"]


def save(fig, path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format=str(path).rsplit(".", 1)[-1])
    plt.close(fig)


def plot_run(res: SimulationResult, path, title: str = "") -> None:
    """Angles, tracking error (if a reference), tip deflection and motor torque."""
    nrow = 4 if res.has_reference else 3
    fig, ax = plt.subplots(nrow, 1, figsize=(8, 2.2 * nrow), sharex=True)
    N = res.model.params.gear_ratio
    ax[0].plot(res.t, res.theta_J, label=r"$\theta_J$")
    ax[0].plot(res.t, res.theta_M / N, "--", lw=0.8, label=r"$\theta_M/N$")
    if res.has_reference:
        ax[0].plot(res.t, res.ref[:, 0], ":", color="k", label=r"$\theta^*$")
    ax[0].set_ylabel("angle [rad]")
    ax[0].legend(loc="upper right", fontsize=8)
    i = 1
    if res.has_reference:
        ax[1].plot(res.t, np.degrees(res.error))
        ax[1].set_ylabel("error [deg]")
        i = 2
    ax[i].plot(res.t, res.u_tip * 1e3)
    ax[i].set_ylabel("tip defl. [mm]")
    ax[i + 1].step(res.t, res.tau, where="post", lw=0.8)
    ax[i + 1].set_ylabel(r"$\tau_M$ [N m]")
    ax[-1].set_xlabel("t [s]")
    for a in ax:
        a.grid(alpha=0.3)
    model = f"{res.plant} plant, n={res.model.n_modes}, model '{res.model.nonlinearity}'"
    fig.suptitle((title + "\n" if title else "") + model, fontsize=10)
    fig.tight_layout()
    save(fig, path)


def plot_modes(modes, path, n_show: int | None = None, title: str = "") -> None:
    """The first mode shapes phi_i(x), normalised to a unit tip value (paper Fig. 6)."""
    L = modes.params.length
    x = np.linspace(0.0, L, 300)
    phi = modes.shape(x)
    k = modes.n if n_show is None else min(n_show, modes.n)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(k):
        scale = np.abs(phi[i]).max()
        ax.plot(x, phi[i] / scale,
                label=rf"mode {i + 1}: $\beta L$={modes.beta_L[i]:.4f}, "
                      rf"$\omega$={modes.omega[i]:.1f} rad/s")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel(r"$\phi_i(x)$ / max$|\phi_i|$")
    ax.set_title(title or f"Clamped-mass assumed modes (tip mass {modes.params.tip_mass:g} kg)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)


def plot_compare(series, path, ylabel: str, title: str = "", xlabel: str = "t [s]",
                 step: bool = False, logy: bool = False, marker: str | None = None,
                 decades: float = 7.0) -> None:
    """Several (label, t, y) curves on one axis; ``logy``: |y| on a log scale (curves
    spanning decades, as hub errors of different designs), down to ``decades`` below the
    largest value; ``marker``: a matplotlib marker at each point (few points: a sweep)."""
    fig, ax = plt.subplots(figsize=(8, 3.4))
    top = 0.0
    for label, t, y in series:
        if logy:
            y = np.abs(np.asarray(y, float))
            y[y == 0] = np.nan       # no zero on a log axis
            if np.isfinite(y).any():
                top = max(top, float(np.nanmax(y[np.isfinite(y)])))
        if step:
            ax.step(t, y, where="post", lw=0.8, label=label)
        else:
            ax.plot(t, y, lw=0.9, label=label, marker=marker)
    if logy:
        ax.set_yscale("log")
        if top > 0:
            ax.set_ylim(bottom=top * 10.0 ** -decades)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)


def plot_campbell(data, path) -> None:
    """Chain frequencies against steady hub speed for each model option."""
    w = np.asarray(data["speeds_rad_s"])
    fig, ax = plt.subplots(figsize=(7, 4))
    styles = ["-", "--", ":", "-."]
    for k, (name, rows) in enumerate(data["models"].items()):
        f = np.asarray(rows)
        for j in range(min(2, f.shape[1])):
            ax.plot(w, f[:, j], styles[k % 4], color=f"C{j}",
                    label=f"{name}, mode {j + 1}" if j == 0 or k == 0 else None)
    ax.plot(w, w, color="0.6", lw=0.8, label="1x hub speed")
    ax.set_xlabel("hub speed [rad/s]")
    ax.set_ylabel("chain frequency [rad/s]")
    ax.set_title("Campbell diagram: free-chain flexible modes at steady spin")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)


_OUTPUT_UNITS = {"theta_M": "rad", "theta_J": "rad", "u_tip": "m", "root_strain": "-",
                 "tip_acceleration": "m/s$^2$"}


def plot_bode(w, responses: dict, poles, zeros: dict, path, title: str = "") -> None:
    """Magnitude and phase of each channel tau_M -> output, poles and zeros marked.

    ``w`` (rad/s), ``responses`` name -> complex G(jw), ``poles`` the chain's natural
    frequencies (rad/s, drawn on every channel), ``zeros`` name -> complex zeros (drawn
    at |z| on their channel: o on the imaginary axis, s real, d complex; a filled marker
    for a right-half-plane, non-minimum-phase zero).
    """
    names = list(responses)
    fig, ax = plt.subplots(len(names), 2, figsize=(10, 2.3 * len(names)), sharex=True,
                           squeeze=False)
    for i, name in enumerate(names):
        g = np.asarray(responses[name])
        mag, ph = ax[i, 0], ax[i, 1]
        mag.loglog(w, np.abs(g), color=f"C{i}")
        ph.semilogx(w, np.degrees(np.unwrap(np.angle(g))), color=f"C{i}")
        for p in poles:
            for a in (mag, ph):
                a.axvline(p, color="0.6", ls="--", lw=0.7)
        lo = np.abs(g)[np.isfinite(g)].min() if np.any(np.isfinite(g)) else 1.0
        for z in zeros.get(name, ()):
            r = abs(z)
            if r <= 0 or not (w[0] <= r <= w[-1]):
                continue
            if abs(z.real) <= 1e-6 * r:
                marker = "o"
            elif abs(z.imag) <= 1e-6 * r:
                marker = "s"
            else:
                marker = "d"
            face = f"C{i}" if z.real > 1e-6 * r else "none"
            mag.plot([r], [lo], marker, color=f"C{i}", mfc=face, ms=7, clip_on=False)
            mag.axvline(r, color=f"C{i}", ls=":", lw=0.8)
        mag.set_ylabel(f"|{name}/tau_M|\n[{_OUTPUT_UNITS.get(name, '')}/N m]", fontsize=8)
        ph.set_ylabel("phase [deg]", fontsize=8)
        for a in (mag, ph):
            a.grid(alpha=0.3, which="both")
    for a in ax[-1]:
        a.set_xlabel("frequency [rad/s]")
    ax[0, 0].set_title("magnitude (dashed: poles; dotted, markers: zeros)", fontsize=9)
    ax[0, 1].set_title("phase", fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save(fig, path)
