"""Quick start: the paper's arm, its modes, and fuzzy SMC on the rigid (slow) model.

Run:  .venv/bin/python examples/quickstart.py
"""

import numpy as np

import flexarm as fa

model = fa.ArmModel(fa.TABLE_I, n_modes=2)
print("beta L:", model.modes.beta_L)
print("clamped omega [rad/s]:", model.modes.omega)
print("chain frequencies, free [rad/s]:", model.chain_frequencies())

ref = fa.Sine(amplitude=2.0, frequency=1.0)           # theta* = 2 sin(2 pi t)
dist = fa.Disturbance(20.0, 1.0, entry="acceleration")  # E(t) = 20 sin(t)
for name, ctrl in [
    ("SMC", fa.SMC(model, ref, lam=70.0, gain=22.0)),
    ("fuzzy SMC", fa.FuzzySMC.design(model, ref, lam=70.0, rho=2.0, disturbance_bound=20.0)),
]:
    res = fa.simulate(fa.RigidPlant(model), ctrl, duration=5.0, disturbance=dist)
    after = res.t >= 1.0
    err = np.degrees(np.abs(res.error[after]).max())
    tv = np.abs(np.diff(res.tau[after])).sum() / 4.0
    print(f"{name:>10}: {res.message}; max |e| = {err:.4f} deg, torque TV = {tv:.1f} N m/s")
