"""The paper's section V on the rigid model, computed from the stated settings.

Tolerances are the paper's own claims (SMC 0.05 deg, fuzzy SMC 0.015 deg); the fuzzy
scaling gains come from FuzzySMC.design_gains, whose rules do not look at the results.
"""

import numpy as np
import pytest

import flexarm as fa


@pytest.fixture(scope="module")
def rigid_runs():
    model = fa.ArmModel(n_modes=2)
    ref = fa.Sine(2.0, 1.0)
    dist = fa.Disturbance(20.0, 1.0, entry="acceleration")
    smc = fa.SMC(model, ref, lam=70.0, gain=22.0, sample_time=1e-3)
    fsmc = fa.FuzzySMC.design(model, ref, lam=70.0, rho=2.0, disturbance_bound=20.0, xi=2.0)
    out = {}
    for k, c in (("smc", smc), ("fsmc", fsmc)):
        r = fa.simulate(fa.RigidPlant(model), c, 5.0, dist)
        assert r.success
        w = r.t >= 1.0
        out[k] = (np.degrees(np.abs(r.error[w]).max()),
                  np.abs(np.diff(r.tau[w])).sum() / (r.t[w][-1] - r.t[w][0]))
    return out


def test_smc_error_within_paper_claim(rigid_runs):
    assert rigid_runs["smc"][0] <= 0.05


def test_fuzzy_smc_error_and_chattering(rigid_runs):
    e_f, tv_f = rigid_runs["fsmc"]
    assert e_f <= 0.015
    assert tv_f < rigid_runs["smc"][1]


def test_fuzzy_error_matches_the_deadbeat_prediction(rigid_runs):
    # with the deadbeat s-gain the steady error is (|E| - rho) Ts / lambda
    predicted = np.degrees((20.0 - 2.0) * 1e-3 / 70.0)
    assert rigid_runs["fsmc"][0] == pytest.approx(predicted, rel=0.02)
