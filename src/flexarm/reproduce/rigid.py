"""Section 1: the paper's SMC and fuzzy SMC on the rigid (slow) model; Fig. 6, the modes."""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from ..control import SMC, FuzzySMC, Sine
from ..io.plotting import plot_compare, plot_modes
from ..sim import Disturbance, RigidPlant, run_metrics, simulate
from .common import PAPER
from .common import fmt as _fmt

__all__ = ["rigid_section", "modes_section"]


def rigid_section(out, dur, lines, metrics, settings):
    model = ArmModel(n_modes=PAPER["n_modes"])
    ref = Sine(PAPER["reference_amplitude"], PAPER["reference_frequency"])
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"],
                       entry="acceleration")
    smc = SMC(model, ref, PAPER["lambda"], PAPER["disturbance_amplitude"] + PAPER["rho"],
              sample_time=PAPER["sample_time"])
    fsmc = FuzzySMC.design(model, ref, lam=PAPER["lambda"], rho=PAPER["rho"],
                           disturbance_bound=PAPER["disturbance_amplitude"], xi=PAPER["rho"],
                           sample_time=PAPER["sample_time"])
    runs = {}
    for key, c in (("smc", smc), ("fsmc", fsmc)):
        res = simulate(RigidPlant(model), c, dur, dist)
        runs[key] = res
        metrics.setdefault("rigid", {})[key] = run_metrics(res, 1.0)
        settings.setdefault("rigid", {})[key] = c.settings()
    settings["rigid"]["disturbance"] = {"amplitude": dist.amplitude, "frequency": dist.frequency,
                                        "entry": dist.entry}
    settings["rigid"]["reference"] = {"type": "sine", "amplitude": ref.amplitude,
                                      "frequency": ref.frequency}
    settings["rigid"]["plant"] = "rigid (slow model, eq. 22)"
    s, f = runs["smc"], runs["fsmc"]
    plot_compare([("reference", s.t, s.ref[:, 0]), ("SMC", s.t, s.theta_J)],
                 out / "fig4a_smc_tracking.png", r"$\theta_J$ [rad]",
                 "Fig. 4a: sliding-mode tracking (rigid model)")
    plot_compare([("reference", f.t, f.ref[:, 0]), ("fuzzy SMC", f.t, f.theta_J)],
                 out / "fig4b_fsmc_tracking.png", r"$\theta_J$ [rad]",
                 "Fig. 4b: fuzzy sliding-mode tracking (rigid model)")
    plot_compare([("SMC", s.t, np.degrees(s.error)), ("fuzzy SMC", f.t, np.degrees(f.error))],
                 out / "fig4c_errors.png", "error [deg]", "Fig. 4c: position errors")
    plot_compare([("SMC", s.t, s.tau), ("fuzzy SMC", f.t, f.tau)], out / "fig5_torque.png",
                 r"$\tau_M$ [N m]", "Fig. 5: control torque", step=True)
    ms, mf = metrics["rigid"]["smc"], metrics["rigid"]["fsmc"]
    lines += [
        "## 1. Section V on the rigid (slow) model: SMC and fuzzy SMC", "",
        "Settings: reference 2 sin(2 pi t) rad; disturbance E(t) = 20 sin(t) rad/s^2 entering "
        "as an acceleration-level lumped uncertainty (eqs. 28-29); lambda = 70; sample time "
        "1 ms, zero-order hold; rigid plant of eq. 22 (M_s = I_0 + N^2 J_M = "
        f"{model.slow_inertia:.4f} kg m^2). Errors after a 1 s settling window.", "",
        "* SMC (eq. 26): switching gain rho_hat = |E| + xi = 20 + 2 = 22, pure sgn(s).",
        "* Fuzzy SMC: paper's 9 rules, triangular sets, additive reading "
        "-rho sgn(s) + k_u Delta_rho with rho = 2, defuzzification by eq. 25 (weighted average "
        "of the set centres), min t-norm. Scaling gains from `FuzzySMC.design_gains`: "
        f"k_u = {fsmc._cp[8]:.4g} (rule R2 covers |E| + xi), k_s = {fsmc._cp[6]:.4g} (deadbeat "
        f"small-signal gain 1/Ts), k_ds = {fsmc._cp[7]:.4g} (universe edge at the largest ds). "
        "Predicted steady bound (|E| - rho) Ts / lambda = "
        f"{np.degrees((20 - 2) * 1e-3 / 70):.4f} deg.", "",
        "| controller | max abs e [deg] | RMS e [deg] | max abs tau [N m] | torque TV [N m/s] |",
        "|---|---|---|---|---|",
        f"| SMC | {_fmt(ms['max_abs_error_deg'])} | {_fmt(ms['rms_error_deg'])} | "
        f"{_fmt(ms['max_abs_torque_Nm'])} | {_fmt(ms['torque_tv_per_s'])} |",
        f"| fuzzy SMC | {_fmt(mf['max_abs_error_deg'])} | {_fmt(mf['rms_error_deg'])} | "
        f"{_fmt(mf['max_abs_torque_Nm'])} | {_fmt(mf['torque_tv_per_s'])} |", "",
        "Paper: SMC 0.05 deg, fuzzy SMC 0.015 deg, fuzzy torque less chattering.", "",
        "![Fig 4a](fig4a_smc_tracking.png)", "![Fig 4b](fig4b_fsmc_tracking.png)",
        "![Fig 4c](fig4c_errors.png)", "![Fig 5](fig5_torque.png)", ""]
    return model


def modes_section(out, model, lines):
    """Fig. 6: the first assumed modes of the model of section 1."""
    plot_modes(model.modes, out / "fig6_modes.png", title="Fig. 6: the first assumed modes")
    lines += ["## Fig. 6: the first assumed modes", "",
              f"beta L = {', '.join(f'{v:.5f}' for v in model.modes.beta_L)}; omega = "
              f"{', '.join(f'{v:.2f}' for v in model.modes.omega)} rad/s.", "",
              "![Fig 6](fig6_modes.png)", ""]
