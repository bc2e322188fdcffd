"""The singular-perturbation split: slow model, quasi-steady deflections, fast LQR gains.

Compares the corrected fast subsystem with the paper's literal eq. 24 and the paper's
K_opt, and shows why the continuous gain fails when sampled at 1 ms.
"""

import numpy as np

import flexarm as fa
from flexarm.control.analysis import sampled_closed_loop

model = fa.ArmModel(n_modes=1)
sp = fa.SingularPerturbation(model)
print(f"k_c = {sp.k_c:.2f}, mu = {sp.mu:.4e}, eps = {sp.epsilon:.4f}, H11 = {sp.H[0, 0]:.1f}")
q_bar, d_bar = sp.quasi_steady(tau_bar=0.1)
print(f"quasi-steady at tau_bar = 0.1 N m: q_bar = {q_bar}, delta_bar = {d_bar:.3e} rad")
for form in ("corrected", "paper"):
    fb = fa.FastFeedback.lqr(model, Q=(100, 10, 10, 10), R=100, form=form)
    print(f"LQR on the {form} fast model: K = {np.round(fb.gain_scaled, 4)}")
print("paper K_opt:", fa.PAPER_FAST_GAIN)

m2 = fa.ArmModel(n_modes=2)
slow = fa.SMC(m2, fa.NoReference(), 5.0, 5.0, boundary_layer=1.0)
for name, fast in [("continuous LQR", fa.FastFeedback.lqr(m2)),
                   ("discrete LQR (R = 1e4)", fa.FastFeedback.dlqr(m2, 1e-3, R=1e4))]:
    _, z = sampled_closed_loop(m2, fa.Composite(slow, fast))
    print(f"{name}: spectral radius of the 1 ms loop = {np.abs(z).max():.4f}")
