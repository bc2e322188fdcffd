"""Figures: a run's time series, mode shapes, and comparisons for the report."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..sim import SimulationResult  # noqa: E402
from .files import atomic_path  # noqa: E402

__all__ = ["plot_run", "plot_modes", "plot_compare", "plot_campbell", "save"]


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
                 step: bool = False) -> None:
    """Several (label, t, y) curves on one axis."""
    fig, ax = plt.subplots(figsize=(8, 3.4))
    for label, t, y in series:
        if step:
            ax.step(t, y, where="post", lw=0.8, label=label)
        else:
            ax.plot(t, y, lw=0.9, label=label)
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
