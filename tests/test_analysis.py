"""Linear sampled-data analysis: gains read off the compiled laws, exact ZOH loop poles."""

import numpy as np
import pytest

import flexarm as fa
from flexarm.arm import SensorSet
from flexarm.control import kernel as ck
from flexarm.control.analysis import (
    block_closed_loop,
    block_torque_response,
    controller_gain,
    controller_linearization,
    pole_summary,
    sampled_closed_loop,
    sampled_plant,
)
from flexarm.control.hub_loop import hub_loop_blocks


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


def test_fuzzy_memory_linearisation_by_hand():
    """The fuzzy law's memory: F_m on s_prev and the filter pole, against the formulas.

    Inside the universes, with s = 0 and ds varying alone, Delta rho is linear in ds with
    slope c = d Delta rho / d ds_n (read from fuzzy_delta_rho), so
    tau = (M_s/N) k_u c k_ds ds_f with ds_f = a ds_f,prev + (1 - a)(s - s_prev)/Ts.
    """
    m = fa.ArmModel(n_modes=2)
    Ts, wc, kds, ku = 1e-3, 20.0, 0.05, 16.5
    c = fa.FuzzySMC(m, fa.NoReference(), lam=10.0, rho=2.0, input_gain_s=1.0,
                    input_gain_ds=kds, output_gain=ku, ds_filter=wc, sample_time=Ts)
    Fx, Fm, Gx, Gm = controller_linearization(c, m)
    a = np.exp(-wc * Ts)
    h = 1e-6
    slope = float(fa.fuzzy_delta_rho(0.0, h)) / h
    ms, N = m.slow_inertia, m.params.gear_ratio
    mem = list(ck.CS_MEMORY)
    i_prev, i_f = mem.index(ck.CS_SPREV), mem.index(ck.CS_DSF)
    # tau depends on s_prev through ds_f: d tau / d s_prev = -(M_s/N) k_u c k_ds (1 - a)/Ts
    assert -Fm[i_prev] == pytest.approx(-ms / N * ku * slope * kds * (1 - a) / Ts, rel=1e-5)
    assert -Fm[i_f] == pytest.approx(ms / N * ku * slope * kds * a, rel=1e-5)
    assert Gm[i_f, i_f] == pytest.approx(a, rel=1e-6)
    # the next s_prev is this sample's s = de + lam e
    assert Gx[i_prev, 1] == pytest.approx(10.0, rel=1e-6)
    assert Gx[i_prev, m.layout.dtheta_J] == pytest.approx(1.0, rel=1e-6)


def test_relay_has_no_small_signal_gain():
    m = fa.ArmModel(n_modes=2)
    relay = fa.SMC(m, fa.NoReference(), 10.0, 22.0)      # pure sgn
    layer = fa.SMC(m, fa.NoReference(), 10.0, 0.0)       # no switching at all
    np.testing.assert_allclose(controller_gain(relay, m), controller_gain(layer, m), atol=1e-9)


def test_raw_ds_destabilises_the_flexible_composite_and_the_filter_cures_it():
    # docs/flexible-design-notes.md: the fuzzy ds channel on the raw difference of the hub
    # rate feeds the hub acceleration back; low-passed at omega_1 the loop is stable
    m = fa.ArmModel(n_modes=2)
    d = fa.design_flexible(m)
    fast = d.fast(m)
    kw = dict(lam=d.lam, rho=d.rho, disturbance_bound=d.disturbance_bound, xi=d.xi,
              s_gain=d.s_gain)
    raw = fa.Composite(fa.FuzzySMC.design(m, None, **kw), fast)
    filt = fa.Composite(fa.FuzzySMC.design(m, None, ds_filter=d.ds_filter, **kw), fast)
    assert np.abs(sampled_closed_loop(m, raw)[1]).max() > 1.5
    assert np.abs(sampled_closed_loop(m, filt)[1]).max() < 1.0


def test_torque_response_is_the_loops_steady_response():
    """block_torque_response against a time-domain run of the same sampled loop driven by a
    sinusoidal torque at the motor: the joint reading's steady amplitude and phase, to
    1e-6 relative (an independent route: iteration, not the resolvent).  The beam has
    modal damping 0.05 here, so that the run's start has died out (TABLE I's clamped mode
    would ring for minutes)."""
    rig, ts = SensorSet.rig(), 1e-3
    model = fa.ArmModel(fa.TABLE_I.replace(modal_damping=0.05), 2)
    servo = hub_loop_blocks(model, rig, 80.0, ts)
    plant = sampled_plant(model, ts, rig)
    Acl, _, n = block_closed_loop(servo, ts, rig, model, plant)
    _, Pg, Cp = plant
    w = 3 * 2 * np.pi
    (H,) = block_torque_response(servo, ts, rig, model, [w], 1, plant)
    x = np.zeros(Acl.shape[0])
    b = np.zeros(Acl.shape[0])
    b[:n] = Pg[:, 0]
    N = 20000
    y = np.empty(N)
    for k in range(N):
        y[k] = Cp[1] @ x[:n]
        x = Acl @ x + b * np.cos(w * k * ts)
    tail = np.arange(N - 1000, N)   # the last second, 3 whole periods
    c = 2.0 / tail.size * (y[tail] @ np.exp(-1j * w * tail * ts))
    assert c == pytest.approx(H, rel=1e-6)
