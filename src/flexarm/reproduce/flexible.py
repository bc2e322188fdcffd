"""Sections 3 and 4: the paper's composite design on the full flexible plant, and the
re-tuned composite of ``design_flexible``."""

from __future__ import annotations

import numpy as np

from ..arm import NONLINEARITIES, ArmModel
from ..control import (
    Composite,
    FastFeedback,
    FuzzySMC,
    Sine,
    design_flexible,
)
from ..io.plotting import plot_run
from ..sim import Disturbance, FlexiblePlant, run_metrics, simulate
from .common import PAPER
from .common import fmt as _fmt

__all__ = ["paper_design_on", "flexible_section", "retuned_section"]


def paper_design_on(model, dur, ref=None):
    """The paper's composite (fuzzy SMC, lambda = 70, deadbeat s-gain, continuous LQR fast
    gain), reading the state, on the full plant of ``model`` with E(t): (result, controller).
    ``ref``: the paper's sine by default."""
    if ref is None:
        ref = Sine(PAPER["reference_amplitude"], PAPER["reference_frequency"])
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"])
    slow = FuzzySMC.design(model, ref, lam=PAPER["lambda"], rho=PAPER["rho"],
                           sample_time=PAPER["sample_time"])
    ctrl = Composite(slow, FastFeedback.lqr(model, PAPER["Q"], PAPER["R"], "corrected"))
    return simulate(FlexiblePlant(model), ctrl, dur, dist), ctrl


def flexible_section(out, dur, lines, metrics, settings):
    """The paper's composite design on the full plant, for the default and the paper model."""
    runs = {}
    default = NONLINEARITIES[0]
    for nl in (default, "paper"):
        model = ArmModel(n_modes=PAPER["n_modes"], nonlinearity=nl)
        res, ctrl = paper_design_on(model, dur)
        runs[nl] = run_metrics(res, 1.0)
        if nl == default:
            settings["flexible_paper_design"] = {"controller": ctrl.settings(),
                                                 "plant": "flexible", "n_modes": model.n_modes,
                                                 "models": [default, "paper"]}
            if res.t.size > 1:
                plot_run(res, out / "flexible_paper_design.png",
                         "paper composite design, full plant")
    metrics["flexible_paper_design"] = dict(runs[default])
    metrics["flexible_paper_design"]["nonlinearity"] = default
    metrics["flexible_paper_design"]["paper_model"] = runs["paper"]
    model = ArmModel(n_modes=PAPER["n_modes"])
    free = model.chain_frequencies()
    locked = model.chain_frequencies(motor_locked=True)
    lines += ["## 3. The paper's composite design on the full flexible plant", "",
              "Full nonlinear plant, n = 2, same reference and disturbance (acceleration entry, "
              "matched through the motor torque M_s E / N), fuzzy SMC with lambda = 70 and the "
              "deadbeat s-gain, plus the continuous-time LQR fast gain from the paper's Q and R.",
              "",
              "| plant model | status | message |", "|---|---|---|"]
    for nl in (default, "paper"):
        lines.append(f"| {nl} | {runs[nl]['status']} | {runs[nl]['message']} |")
    lines += ["",
              "Diagnosis, time-scale separation: the slow loop's bandwidth (lambda = 70 rad/s, "
              "and 1/Ts = 1000 rad/s in the fuzzy s-loop) lies above the first flexible "
              f"frequencies ({free[0]:.1f} rad/s free chain, {locked[0]:.1f} rad/s motor locked), "
              "so the premise slow << fast fails. The continuous LQR gain also acts on the gear "
              f"mode ({free[-1]:.0f} rad/s), above the Nyquist frequency of the 1 ms controller "
              f"({np.pi / PAPER['sample_time']:.0f} rad/s): the sampled loop is unstable whatever "
              "the slow gains (`flexarm.control.analysis.sampled_closed_loop`). The model "
              "option does not "
              "change this conclusion.", ""]
    if (out / "flexible_paper_design.png").exists():
        lines += ["![paper design](flexible_paper_design.png)", ""]


def _retuned_why(d):
    radii = ", ".join(f"R={k:g}: {v:.4f}" for k, v in d.radii.items())
    return [
        "Every setting follows from a stated rule (`flexarm.design_flexible`, "
        "`docs/flexible-design-notes.md`); none was adjusted to a simulated result:",
        f"* time-scale separation: lambda = g = omega_1 / {d.separation:g} = {d.lam:.3f} rad/s, "
        f"with omega_1 = {d.omega_1:.2f} rad/s the first chain frequency with the motor locked "
        "(the fuzzy s-gain g replaces the deadbeat 1/Ts, `s_gain`);",
        f"* the slow law sees the slow band only: the fuzzy ds channel (a difference of the "
        f"measured hub rate, which carries the flexible and gear modes) is low-passed at "
        f"omega_1 = {d.ds_filter:.2f} rad/s. With the raw difference the linearised sampled "
        "composite loop is unstable for every R tried (the fuzzy ds loop feeds the hub's "
        "acceleration back);",
        "* fast gain designed in discrete time (`FastFeedback.dlqr`, ZOH at 1 ms) with the "
        "paper's Q; R is the first decade up from the paper's 100 for which the linearised "
        "sampled composite loop (plant, fuzzy law with its memory and filter, fast gain; "
        f"`flexarm.control.analysis.sampled_closed_loop`) is stable (spectral radii: {radii}), so "
        f"R = {_fmt(d.R, 'g')};",
        "* fuzzy output gain k_u covers |E| + xi = 22 (rule R2), rho = 2 with the pure sgn, "
        "as the paper;",
        f"* actuator limit {d.torque_limit} N m, the peak torque of the rig's Yaskawa "
        "SGMAH-02A motor;",
        "* the arm starts on the reference (dtheta_J(0) = 4 pi rad/s), as a low-bandwidth loop "
        "would otherwise spend seconds catching up.", ""]


def retuned_section(out, dur, lines, metrics, settings, runs):
    model = ArmModel(n_modes=PAPER["n_modes"])
    d = design_flexible(model, PAPER["sample_time"], rho=PAPER["rho"],
                        disturbance_bound=PAPER["disturbance_amplitude"], xi=PAPER["rho"],
                        Q=PAPER["Q"])
    ref = Sine(PAPER["reference_amplitude"], PAPER["reference_frequency"])
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"])
    x0 = model.rest_state()
    x0[model.layout.dtheta_J] = ref(0.0)[1]
    x0[model.layout.dtheta_M] = model.params.gear_ratio * ref(0.0)[1]
    why = _retuned_why(d)
    settings["flexible_retuned"] = {"design": d.settings(), "nonlinearity": model.nonlinearity,
                                    "initial_dtheta_J": float(x0[model.layout.dtheta_J])}
    if not d.stable:
        metrics["flexible_retuned"] = {"status": "no_stable_R", "max_abs_error_deg": None,
                                       "radii": {f"{k:g}": v for k, v in d.radii.items()}}
        lines += ["## 4. Re-tuned composite design", "", *why,
                  "No R in the candidate list gives a stable sampled loop.", ""]
        return d
    c = d.composite(model, ref)
    res = simulate(FlexiblePlant(model), c, dur, dist, x0=x0)
    m = run_metrics(res, 1.0)
    m_nd = run_metrics(simulate(FlexiblePlant(model), d.composite(model, ref), dur, None,
                                x0=x0), 1.0)
    res_so = simulate(FlexiblePlant(model), d.composite(model, ref, False), dur, dist, x0=x0)
    m_so = run_metrics(res_so, 1.0)
    runs["sine"] = [("re-tuned composite", res, m.get("max_abs_error_deg")),
                    ("slow law only", res_so, m_so.get("max_abs_error_deg"))]
    metrics["flexible_retuned"] = {**m, "nonlinearity": model.nonlinearity, "R": d.R,
                                   "lambda": d.lam, "ds_filter": d.ds_filter,
                                   "without_disturbance": m_nd, "slow_only": m_so}
    settings["flexible_retuned"]["controller"] = c.settings()
    if res.t.size > 1:
        plot_run(res, out / "flexible_retuned.png", "re-tuned composite, paper reference")
    lines += ["## 4. Re-tuned composite design on the full plant (paper reference)", "", *why,
              "| run | status | max abs e [deg] | max abs tip [mm] | max abs tau [N m] | "
              "torque TV [N m/s] |", "|---|---|---|---|---|---|"]
    for name, mm in (("composite, with E(t)", m), ("composite, no disturbance", m_nd),
                     ("slow law only, with E(t)", m_so)):
        lines.append(f"| {name} | {mm['status']} | {_fmt(mm.get('max_abs_error_deg'))} | "
                     f"{_fmt(mm.get('max_abs_tip_mm'))} | {_fmt(mm.get('max_abs_torque_Nm'))} | "
                     f"{_fmt(mm.get('torque_tv_per_s'))} |")
    lines += ["", "The tip deflects by about 16 cm quasi-statically at the reference's 79 rad/s^2: "
              "that is the arm's physics, not a control failure. The tracking error is the "
              "price of a slow loop kept below the first flexible frequency.", "",
              "![retuned](flexible_retuned.png)", ""]
    return d
