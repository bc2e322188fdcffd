"""``flexarm reproduce``: the paper's section V, recomputed from stated settings.

Every number in ``report.md`` and ``metrics.json`` is what the code computes from the
settings written next to it; nothing is fitted to the paper's printed values.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .arm import NONLINEARITIES, ArmModel
from .control import (
    PAPER_FAST_GAIN,
    SMC,
    Composite,
    FastFeedback,
    FuzzySMC,
    Quintic,
    Sine,
    SingularPerturbation,
    design_flexible,
)
from .io.files import write_json, write_text
from .io.plotting import plot_compare, plot_modes, plot_run
from .io.tomlfile import dumps_toml
from .sim import Disturbance, FlexiblePlant, RigidPlant, run_metrics, simulate

__all__ = ["reproduce", "PAPER", "ANIMATION_FPS"]

#: frames per second of the report's animations (full run, --quick): at 15 fps the two
#: GIFs are 135 frames, about 2 s of a 7 s warm run (benchmarks/results.md)
ANIMATION_FPS = (15.0, 5.0)

PAPER = {"lambda": 70.0, "rho": 2.0, "disturbance_amplitude": 20.0, "disturbance_frequency": 1.0,
         "reference_amplitude": 2.0, "reference_frequency": 1.0, "sample_time": 1e-3,
         "Q": [100.0, 10.0, 10.0, 10.0], "R": 100.0, "n_modes": 2}


def _fmt(v, spec=".4g"):
    return "diverged" if v is None else format(v, spec)


def _rigid_section(out, dur, lines, metrics, settings):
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


def _lqr_section(lines, metrics, settings):
    rows = []
    out = {}
    for n in (1, 2):
        model = ArmModel(n_modes=n)
        sp = SingularPerturbation(model)
        for form in ("corrected", "paper"):
            fb = FastFeedback.lqr(model, PAPER["Q"], PAPER["R"], form)
            eig = fb.closed_loop_eigenvalues("corrected")
            out[f"n{n}_{form}"] = {"gain_scaled": fb.gain_scaled.tolist(),
                                   "closed_loop_eig_corrected": [str(e) for e in eig]}
            rows.append((n, f"LQR on {form} A_f", fb.gain_scaled, eig))
        pg = FastFeedback.from_gain(model, "paper")
        eig = pg.closed_loop_eigenvalues("corrected")
        out[f"n{n}_paper_gain"] = {"gain_scaled": pg.gain_scaled.tolist(),
                                   "closed_loop_eig_corrected": [str(e) for e in eig]}
        rows.append((n, "paper K_opt", pg.gain_scaled, eig))
        if n == 1:
            head = (f"k_c = {sp.k_c:.2f}, mu = {sp.mu:.4e}, epsilon = {sp.epsilon:.4f}, "
                    f"H11 = {sp.H[0, 0]:.1f}.")
    metrics["lqr"] = {"paper_gain": list(PAPER_FAST_GAIN),
                      "computed_gain_corrected": out["n1_corrected"]["gain_scaled"],
                      "computed_gain_literal": out["n1_paper"]["gain_scaled"],
                      "Q": PAPER["Q"], "R": PAPER["R"], "details": out}
    settings["lqr"] = {"Q": PAPER["Q"], "R": PAPER["R"],
                       "states": "scaled fast states (k_c q~, eps k_c dq, k_c delta~, "
                                 "eps k_c ddelta), fast time"}
    lines += ["## 2. Fast subsystem LQR (Q = diag(100, 10, 10, 10), R = 100)", "", head, "",
              "Gains act on the scaled fast states in fast time. For n = 2 the 4 weights are "
              "applied per kind (modal displacement, modal rate, deflection, rate). "
              "Eigenvalues are of the corrected fast model (rad per unit fast time; multiply "
              "by 1/epsilon for rad/s).", "",
              "| n | gain | K | slowest / fastest closed-loop eigenvalue |", "|---|---|---|---|"]
    for n, name, k, eig in rows:
        eig = sorted(eig, key=abs)
        lines.append(f"| {n} | {name} | {np.array2string(k, precision=4, separator=', ')} | "
                     f"{eig[0]:.3g} / {eig[-1]:.3g} |")
    lines += ["", "The paper's K_opt is not reproduced by any consistent reading of Table I "
              "(`docs/paper-notes.md`); it does stabilise the corrected fast model.", ""]


def _paper_design_on(model, dur):
    ref = Sine(PAPER["reference_amplitude"], PAPER["reference_frequency"])
    dist = Disturbance(PAPER["disturbance_amplitude"], PAPER["disturbance_frequency"])
    slow = FuzzySMC.design(model, ref, lam=PAPER["lambda"], rho=PAPER["rho"],
                           sample_time=PAPER["sample_time"])
    ctrl = Composite(slow, FastFeedback.lqr(model, PAPER["Q"], PAPER["R"], "corrected"))
    return simulate(FlexiblePlant(model), ctrl, dur, dist), ctrl


def _flexible_section(out, dur, lines, metrics, settings):
    """The paper's composite design on the full plant, for the default and the paper model."""
    runs = {}
    default = NONLINEARITIES[0]
    for nl in (default, "paper"):
        model = ArmModel(n_modes=PAPER["n_modes"], nonlinearity=nl)
        res, ctrl = _paper_design_on(model, dur)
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


def _retuned_section(out, dur, lines, metrics, settings, runs):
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


def _rest_to_rest_runs(model, d, ref, label, out, settings, runs):
    rows = {}
    for key, fast in (("composite", True), ("slow_only", False)):
        if fast and not d.stable:
            continue
        c = d.composite(model, ref, fast)
        res = simulate(FlexiblePlant(model), c, 4.0)
        m = run_metrics(res, 1.0, ref)
        r2r = m.get("rest_to_rest", {})
        runs.setdefault("rest_to_rest", []).append(
            (f"{key.replace('_', ' ')}, {label.replace('_', ' ')}", res,
             r2r.get("residual_tip_mm")))
        rows[key] = {**r2r, "status": m["status"], "message": m["message"],
                     "max_abs_tip_mm": m.get("max_abs_tip_mm"),
                     "torque_tv_per_s": m.get("torque_tv_per_s")}
        settings.setdefault("rest_to_rest", {}).setdefault(label, {})[key] = c.settings()
        if out is not None and res.t.size > 1:
            plot_run(res, out / f"rest_to_rest_{key}.png", f"rest-to-rest, {key}")
    comp, slow = rows.get("composite", {}), rows["slow_only"]
    db = None
    if comp.get("residual_tip_mm") and slow.get("residual_tip_mm"):
        db = float(20 * np.log10(slow["residual_tip_mm"] / comp["residual_tip_mm"]))
    rows["reduction_dB"] = db
    return rows


def _rest_to_rest_section(out, lines, metrics, settings, d, runs):
    """Composite against the same slow law alone on a 1 rad / 1 s quintic (no disturbance)."""
    model = ArmModel(n_modes=PAPER["n_modes"])
    ref = Quintic(0.0, 1.0, 0.0, 1.0)
    rows = _rest_to_rest_runs(model, d, ref, "paper_switching", out, settings, runs)
    # the same design with a boundary layer on the switching term: is the fast loop needed
    # once the slow law itself is smooth?
    smooth = design_flexible(model, d.sample_time, d.separation, d.rho, d.disturbance_bound,
                             d.xi, d.Q, boundary_layer=d.rho / d.s_gain)
    srows = _rest_to_rest_runs(model, smooth, ref, "boundary_layer", None, settings, runs)
    metrics["rest_to_rest"] = {**rows, "boundary_layer": {**srows, "phi": smooth.boundary_layer,
                                                          "R": smooth.R}}
    db = rows["reduction_dB"]
    lines += ["## 5. Rest-to-rest move on the full plant", "",
              "1 rad in 1 s (quintic), no disturbance, 4 s run, the re-tuned design of section 4 "
              "against the same slow law without the fast LQR. Window: from 0.5 s after the move "
              "to the end of the run. Settling: within 2% of the move and of L.", "",
              "| slow law | controller | residual tip [mm] | hub error [deg] | settling [s] | "
              "torque TV [N m/s] |", "|---|---|---|---|---|---|"]
    for law, rr in (("fuzzy SMC, sgn (paper)", rows),
                    (f"fuzzy SMC, boundary layer {smooth.boundary_layer:.3g}", srows)):
        for name in ("composite", "slow_only"):
            r = rr.get(name, {})
            lines.append(f"| {law} | {name.replace('_', ' ')} | "
                         f"{_fmt(r.get('residual_tip_mm'))} | {_fmt(r.get('hub_error_deg'))} | "
                         f"{r.get('settling_time_s')} | {_fmt(r.get('torque_tv_per_s'))} |")
    lines += ["", f"Residual vibration reduction by the fast LQR: {_fmt(db, '.1f')} dB with the "
              f"paper's switching law, {_fmt(srows['reduction_dB'], '.1f')} dB with the "
              "boundary-layer law.", "",
              "Reading: with the paper's pure sgn the slow law alone leaves the first flexible "
              "mode almost undamped (its decay over a longer run is in "
              "`docs/flexible-design-notes.md`); the fast LQR damps it within a second of the "
              "window's start. The composite torque "
              "then alternates at the sample rate (its torque TV): the relay's sample-to-sample "
              "switching passes through the fast gain. With a boundary layer the slow law is "
              "smooth, its hub loop alone already damps the beam, and the fast LQR designed on "
              "the frozen-slow fast subsystem adds nothing: that fast model ignores the slow "
              "loop that holds the hub (`docs/flexible-design-notes.md`).", "",
              "![composite](rest_to_rest_composite.png)", "![slow](rest_to_rest_slow_only.png)",
              ""]


def _best(candidates):
    """The (label, result, score) of the lowest finite score; None if there is none."""
    ok = [c for c in candidates if c[2] is not None and np.isfinite(c[2]) and c[1].success]
    return min(ok, key=lambda c: c[2]) if ok else None


def _animation_section(out, lines, metrics, runs, fps):
    """GIFs of the best controller of the sinusoid (section 4) and of the move (section 5)."""
    from .io.animation import animate

    lines += ["## Animations", "",
              f"The arm as simulated (deflection to scale, {fps:g} frames per second, real "
              "time), drawn by `flexarm animate` from the model's own deflected shape: hub, "
              "beam, payload, the rigid reference line at theta* (dashed), the tip's recent "
              "path, and the hub error and torque so far. Each shows the run of its section "
              "with the best score.", ""]
    metrics["animations"] = {}
    for key, name, score in (("sine", "paper sinusoid, full plant", "max abs e [deg]"),
                             ("rest_to_rest", "rest-to-rest move", "residual tip [mm]")):
        best = _best(runs.get(key, []))
        if best is None:
            lines += [f"No stable run of the {name} to animate.", ""]
            continue
        label, res, value = best
        path = out / f"animation_{key}.gif"
        info = animate(res.model, res.columns(), path, fps,
                       title=f"{name}: {label}")
        metrics["animations"][key] = {"file": path.name, "run": label, "frames": info.frames,
                                      "fps": fps, "render_s": info.render_s}
        others = ", ".join(f"{lab} {_fmt(v)}" for lab, _, v in runs[key] if lab != label)
        lines += [f"{name.capitalize()}: {label} ({score} {_fmt(value)}; "
                  f"{others}), {info.frames} frames.", "",
                  f"![{name}]({path.name})", ""]


def reproduce(out: Path, quick: bool = False) -> dict:
    """Run everything and write report.md, metrics.json, settings.toml and figures to out."""
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    dur = 2.0 if quick else 5.0
    lines = ["# flexarm: reproduction of Jia et al., section V", "",
             "Computed by `flexarm reproduce` from the settings written beside each result "
             "(`settings.toml`); nothing is fitted to the paper's numbers. Table I with the "
             "density corrected to 2700 kg/m^3.", ""]
    metrics: dict = {}
    settings: dict = {"paper": dict(PAPER), "duration_s": dur}
    model = _rigid_section(out, dur, lines, metrics, settings)
    plot_modes(model.modes, out / "fig6_modes.png", title="Fig. 6: the first assumed modes")
    lines += ["## Fig. 6: the first assumed modes", "",
              f"beta L = {', '.join(f'{v:.5f}' for v in model.modes.beta_L)}; omega = "
              f"{', '.join(f'{v:.2f}' for v in model.modes.omega)} rad/s.", "",
              "![Fig 6](fig6_modes.png)", ""]
    _lqr_section(lines, metrics, settings)
    _flexible_section(out, dur, lines, metrics, settings)
    runs: dict = {}
    d = _retuned_section(out, dur, lines, metrics, settings, runs)
    _rest_to_rest_section(out, lines, metrics, settings, d, runs)
    _animation_section(out, lines, metrics, runs, ANIMATION_FPS[1 if quick else 0])
    metrics["elapsed_s"] = time.perf_counter() - t0
    write_json(out / "metrics.json", metrics)
    write_text(out / "settings.toml", dumps_toml(settings) + "\n")
    write_text(out / "report.md", "\n".join(lines) + "\n")
    print(f"report written to {out / 'report.md'} ({metrics['elapsed_s']:.1f} s)")
    r = metrics["rigid"]
    print(f"  rigid SMC  max|e| = {_fmt(r['smc']['max_abs_error_deg'])} deg, "
          f"fuzzy SMC max|e| = {_fmt(r['fsmc']['max_abs_error_deg'])} deg")
    return metrics
