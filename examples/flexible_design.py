"""Composite control of the full flexible plant with the documented design rules.

Designs the fuzzy SMC + discrete fast LQR of `flexarm reproduce` (section 4) for Table I,
prints each setting and why, and runs the 1 rad / 1 s rest-to-rest move with and without
the fast loop (docs/flexible-design-notes.md).

    python examples/flexible_design.py
"""

import numpy as np

import flexarm as fa
from flexarm.sim import run_metrics

model = fa.ArmModel(n_modes=2)                  # default "elastica" plant
design = fa.design_flexible(model, sample_time=1e-3)
print(f"omega_1 (motor locked) = {design.omega_1:.2f} rad/s")
print(f"lambda = g = omega_1 / {design.separation:g} = {design.lam:.3f} rad/s, "
      f"fuzzy ds low-passed at {design.ds_filter:.2f} rad/s")
print("spectral radius of the linearised sampled loop per R: "
      + ", ".join(f"{R:g}: {r:.4f}" for R, r in design.radii.items()) + f" -> R = {design.R:g}")

ref = fa.Quintic(0.0, 1.0, 0.0, 1.0)            # 1 rad in 1 s
rows = {}
for label, with_fast in (("composite", True), ("slow law only", False)):
    res = fa.simulate(fa.FlexiblePlant(model), design.composite(model, ref, with_fast), 4.0)
    r2r = run_metrics(res, 1.0, ref)["rest_to_rest"]
    rows[label] = r2r
    print(f"{label:>14}: residual tip {r2r['residual_tip_mm']:.3f} mm, "
          f"hub error {r2r['hub_error_deg']:.4f} deg ({res.message})")
db = 20 * np.log10(rows["slow law only"]["residual_tip_mm"] / rows["composite"]["residual_tip_mm"])
print(f"residual vibration reduction by the fast loop: {db:.1f} dB")
