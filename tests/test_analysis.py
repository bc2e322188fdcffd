"""Linear sampled-data analysis: gains read off the compiled laws, exact ZOH loop poles."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.analysis import controller_gain, pole_summary, sampled_closed_loop


@pytest.fixture(scope="module")
def model():
    return fa.ArmModel(n_modes=2, nonlinearity="linear")


def test_pd_gain_by_hand(model):
    c = fa.PD(model, fa.NoReference(), kp=12.0, kd=3.0)
    F = controller_gain(c, model)
    expect = np.zeros(model.layout.size)
    N = model.params.gear_ratio
    expect[1] = 12.0 / N
    expect[model.layout.dtheta_J] = 3.0 / N
    np.testing.assert_allclose(F, expect, rtol=1e-6, atol=1e-9)


def test_boundary_layer_smc_is_linear_pd(model):
    # inside the layer: tau = -(M_s/N) [(lam + g) de + g lam e], g = gain / phi
    lam, gain, phi = 8.0, 6.0, 2.0
    c = fa.SMC(model, fa.NoReference(), lam, gain, boundary_layer=phi)
    F = controller_gain(c, model)
    g = gain / phi
    ms, N = model.slow_inertia, model.params.gear_ratio
    assert F[1] == pytest.approx(ms / N * g * lam, rel=1e-6)
    assert F[model.layout.dtheta_J] == pytest.approx(ms / N * (lam + g), rel=1e-6)


def test_rigid_pd_poles_match_continuous_design(model):
    # on the flexible linear plant, a gentle PD's slowest poles are the rigid design's
    ms, N = model.slow_inertia, model.params.gear_ratio
    wn, zeta = 3.0, 0.7
    c = fa.PD(model, fa.NoReference(), kp=ms * wn**2, kd=ms * 2 * zeta * wn)
    _, z = sampled_closed_loop(model, c)
    assert np.abs(z).max() < 1.0  # stable (undamped beam modes sit just inside)
    slow = pole_summary(z, c.sample_time)[0]
    assert slow[0] == pytest.approx(wn, rel=0.05)
    assert slow[1] == pytest.approx(zeta, rel=0.1)
    del N


def test_paper_fast_gain_unstable_at_1ms(model):
    # the continuous LQR from the paper's Q, R, applied at 1 ms, destabilises the loop:
    # the gear mode (5.2e3 rad/s) is above the Nyquist frequency (3.1e3 rad/s)
    m = fa.ArmModel(n_modes=2)
    c = fa.Composite(fa.SMC(m, fa.NoReference(), 5.0, 5.0, boundary_layer=1.0),
                     fa.FastFeedback.lqr(m))
    _, z = sampled_closed_loop(m, c)
    assert np.abs(z).max() > 1.0
