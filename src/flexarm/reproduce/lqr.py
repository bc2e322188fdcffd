"""Section 2: the fast subsystem's LQR against the paper's K_opt."""

from __future__ import annotations

import numpy as np

from ..arm import ArmModel
from ..control import PAPER_FAST_GAIN, FastFeedback, SingularPerturbation
from .common import PAPER

__all__ = ["lqr_section"]


def lqr_section(lines, metrics, settings):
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
