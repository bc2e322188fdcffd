"""Each built-in control law against its formula, computed by hand in the test.

Measurement layout (n = 2): y = [theta_M, theta_J, q_1, q_2, dtheta_M, dtheta_J, dq_1, dq_2].
Reference: theta* = 0.5 sin(2 pi 0.7 t + 0.3) + 0.1 with its derivatives written out here.
All comparisons are to 1e-12 relative: the kernel evaluates the same formulas, so only
rounding can differ.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm import (
    PAPER_FAST_GAIN,
    PD,
    SMC,
    ArmModel,
    Composite,
    ComputedTorque,
    ConfigError,
    DesignError,
    FastFeedback,
    FuzzySMC,
    OpenLoop,
    Sine,
    SingularPerturbation,
    fuzzy_delta_rho,
)

MODEL = ArmModel(n_modes=2)
P = MODEL.params
N = P.gear_ratio
MS = MODEL.I0 + N**2 * P.motor_inertia
REF = Sine(amplitude=0.5, frequency=0.7, phase=0.3, offset=0.1)
W = 2 * np.pi * 0.7
RTOL = 1e-12


def ref(t):
    return (0.5 * np.sin(W * t + 0.3) + 0.1, 0.5 * W * np.cos(W * t + 0.3),
            -0.5 * W**2 * np.sin(W * t + 0.3))


def meas(th_j, dth_j, delta=0.0, ddelta=0.0, q=(0.0, 0.0), dq=(0.0, 0.0)):
    """A measured state with theta_M = N (theta_J + delta)."""
    return np.array([N * (th_j + delta), th_j, q[0], q[1],
                     N * (dth_j + ddelta), dth_j, dq[0], dq[1]])


def errors(t, y):
    r, dr, ddr = ref(t)
    return y[1] - r, y[5] - dr, ddr


def sgn(x):
    return float(np.sign(x))


# states on both sides of the sliding surface and on it (s = de + lam e)
CASES = [(0.4, 0.9, 2.0), (0.01, 0.2, -0.5), (1.3, 2.5, 0.0)]


# --- SMC (eq. 26) ---------------------------------------------------------------------------
@pytest.mark.parametrize("t, th, dth", CASES)
def test_smc_sgn(t, th, dth):
    c = SMC(MODEL, REF, lam=70.0, gain=22.0)
    c.reset()
    y = meas(th, dth, delta=1e-3, q=(0.01, -0.002))  # flexible states do not enter
    e, de, ddr = errors(t, y)
    s = de + 70.0 * e
    expected = MS / N * (ddr - 70.0 * de - 22.0 * sgn(s))
    assert c.step(t, y) == pytest.approx(expected, rel=RTOL)
    assert c.last_torque == pytest.approx(expected, rel=RTOL)


def test_smc_on_the_surface_sgn_is_zero():
    t = 0.2
    r, dr, ddr = ref(t)
    e = 1e-3
    y = meas(r + e, dr - 70.0 * e)  # s = 0 up to rounding
    c = SMC(MODEL, REF, lam=70.0, gain=22.0)
    c.reset()
    de = y[5] - dr
    s = de + 70.0 * (y[1] - r)
    expected = MS / N * (ddr - 70.0 * de - 22.0 * sgn(s))
    assert c.step(t, y) == pytest.approx(expected, rel=RTOL)


@pytest.mark.parametrize("t, th, dth", CASES + [(0.3, ref(0.3)[0] + 1e-4, ref(0.3)[1])])
def test_smc_boundary_layer(t, th, dth):
    phi = 0.05
    c = SMC(MODEL, REF, lam=20.0, gain=5.0, boundary_layer=phi)
    c.reset()
    y = meas(th, dth)
    e, de, ddr = errors(t, y)
    s = de + 20.0 * e
    expected = MS / N * (ddr - 20.0 * de - 5.0 * np.clip(s / phi, -1.0, 1.0))
    assert c.step(t, y) == pytest.approx(expected, rel=RTOL)


def test_smc_boundary_layer_is_linear_inside():
    t = 0.3
    r, dr, ddr = ref(t)
    y = meas(r + 1e-4, dr)  # s = 20 * 1e-4 = 2e-3 < phi
    c = SMC(MODEL, REF, lam=20.0, gain=5.0, boundary_layer=0.05)
    c.reset()
    expected = MS / N * (ddr - 0.0 - 5.0 * (20.0 * 1e-4) / 0.05)
    assert c.step(t, y) == pytest.approx(expected, rel=1e-9)  # de rounding at ~1e-16


# --- FuzzySMC ----------------------------------------------------------------------------------
def _fsmc(interp="additive", **kw):
    base = {"lam": 30.0, "rho": 2.0, "input_gain_s": 1.7, "input_gain_ds": 0.05,
            "output_gain": 16.5, "interpretation": interp}
    base.update(kw)
    return FuzzySMC(MODEL, REF, **base)


@pytest.mark.parametrize("defuzz", ["weighted_average", "centroid"])
def test_fuzzy_smc_additive(defuzz):
    c = _fsmc(defuzzification=defuzz)
    c.reset()
    Ts = c.sample_time
    t1, y1 = 0.25, meas(0.9, 2.0)
    t2, y2 = t1 + Ts, meas(0.905, 2.1)
    e1, de1, ddr1 = errors(t1, y1)
    s1 = de1 + 30.0 * e1
    d1 = float(fuzzy_delta_rho(1.7 * s1, 0.0, defuzz))  # first step: s_dot = 0
    tau1 = MS / N * (ddr1 - 30.0 * de1 - 2.0 * sgn(s1) + 16.5 * d1)
    assert c.step(t1, y1) == pytest.approx(tau1, rel=RTOL)
    e2, de2, ddr2 = errors(t2, y2)
    s2 = de2 + 30.0 * e2
    ds = (s2 - s1) / Ts  # backward difference over one sample
    d2 = float(fuzzy_delta_rho(1.7 * s2, 0.05 * ds, defuzz))
    tau2 = MS / N * (ddr2 - 30.0 * de2 - 2.0 * sgn(s2) + 16.5 * d2)
    assert c.step(t2, y2) == pytest.approx(tau2, rel=RTOL)
    assert d2 != pytest.approx(float(fuzzy_delta_rho(1.7 * s2, 0.0, defuzz)))  # ds matters
    # reset forgets s_prev: the same measurement now has s_dot = 0 again
    c.reset()
    tau2_fresh = MS / N * (ddr2 - 30.0 * de2 - 2.0 * sgn(s2)
                           + 16.5 * float(fuzzy_delta_rho(1.7 * s2, 0.0, defuzz)))
    assert c.step(t2, y2) == pytest.approx(tau2_fresh, rel=RTOL)


def test_fuzzy_smc_additive_small_s():
    """Near the surface (inside the universes) with a negative s."""
    c = _fsmc(input_gain_s=90.0, input_gain_ds=0.07)
    c.reset()
    Ts = c.sample_time
    t = 0.4
    s_prev = None
    for k, (de_, e_) in enumerate([(1e-3, -2e-4), (-4e-3, -1e-4)]):
        tk = t + k * Ts
        r, dr, ddr = ref(tk)
        y = meas(r + e_, dr + de_)
        e, de = y[1] - r, y[5] - dr
        s = de + 30.0 * e
        ds = 0.0 if s_prev is None else (s - s_prev) / Ts
        d = float(fuzzy_delta_rho(90.0 * s, 0.07 * ds))
        assert -2.0 < 90.0 * s < 2.0
        expected = MS / N * (ddr - 30.0 * de - 2.0 * sgn(s) + 16.5 * d)
        assert c.step(tk, y) == pytest.approx(expected, rel=RTOL)
        s_prev = s



def test_fuzzy_smc_filtered_ds():
    """ds_filter = w_c: ds_f,k = a ds_f,k-1 + (1 - a)(s_k - s_k-1)/Ts, a = exp(-w_c Ts)."""
    wc = 20.0
    c = _fsmc(input_gain_s=90.0, input_gain_ds=0.07, ds_filter=wc)
    c.reset()
    Ts = c.sample_time
    a = np.exp(-wc * Ts)
    t = 0.4
    s_prev, dsf = None, 0.0
    for k, (de_, e_) in enumerate([(1e-3, -2e-4), (-4e-3, -1e-4), (2e-3, 1e-4)]):
        tk = t + k * Ts
        r, dr, ddr = ref(tk)
        y = meas(r + e_, dr + de_)
        e, de = y[1] - r, y[5] - dr
        s = de + 30.0 * e
        dsf = 0.0 if s_prev is None else a * dsf + (1 - a) * (s - s_prev) / Ts
        d = float(fuzzy_delta_rho(90.0 * s, 0.07 * dsf))
        expected = MS / N * (ddr - 30.0 * de - 2.0 * sgn(s) + 16.5 * d)
        assert c.step(tk, y) == pytest.approx(expected, rel=RTOL)
        s_prev = s
    assert c.settings()["ds_filter"] == wc

def test_fuzzy_smc_adaptive():
    gamma, rmin, rmax, rho0 = 300.0, 0.5, 2.6, 2.0
    c = _fsmc("adaptive", adaptation_rate=gamma, rho_min=rmin, rho_max=rmax, rho=rho0)
    c.reset()
    assert c.rho_hat == rho0
    Ts = c.sample_time
    rho_hat = rho0
    s_prev = None
    ys = [meas(0.6, 1.0), meas(0.62, 1.5), meas(0.5, -3.0), meas(0.3, -2.0), meas(0.2, -1.0)]
    seen_clip = False
    for k, y in enumerate(ys):
        t = 0.1 + k * Ts
        e, de, ddr = errors(t, y)
        s = de + 30.0 * e
        ds = 0.0 if s_prev is None else (s - s_prev) / Ts
        d = float(fuzzy_delta_rho(1.7 * s, 0.05 * ds))
        unclipped = rho_hat - gamma * sgn(s) * d * Ts
        rho_hat = min(max(unclipped, rmin), rmax)
        seen_clip |= unclipped != rho_hat
        expected = MS / N * (ddr - 30.0 * de - rho_hat * sgn(s))
        assert c.step(t, y) == pytest.approx(expected, rel=RTOL), k
        assert c.rho_hat == pytest.approx(rho_hat, rel=RTOL)
        s_prev = s
    assert seen_clip  # the sequence drives rho_hat into a bound
    c.reset()
    assert c.rho_hat == rho0


def test_fuzzy_smc_initial_rho_hat_is_clipped():
    c = _fsmc("adaptive", rho=5.0, rho_min=0.0, rho_max=3.0)
    assert c.rho_hat == 3.0


def test_design_gains_documented_values():
    """k_u = (20 + 2) / (4/3) = 16.5, k_s = 1/(Ts k_u (2/3)), k_ds = 4/(20 + 2 + 16.5 * 2)."""
    g = FuzzySMC.design_gains(lam=70.0, rho=2.0, disturbance_bound=20.0, xi=2.0,
                              sample_time=1e-3)
    assert g["output_gain"] == pytest.approx(16.5, rel=1e-14)
    assert g["input_gain_s"] == pytest.approx(1.0 / (1e-3 * 16.5 * 2.0 / 3.0), rel=1e-14)
    assert g["input_gain_s"] == pytest.approx(90.909, rel=1e-5)
    assert g["input_gain_ds"] == pytest.approx(4.0 / (20.0 + 2.0 + 16.5 * 2.0), rel=1e-14)
    # centroid: the edge output is the NM centroid on the grid (about 4/3), top 16/9
    gc = FuzzySMC.design_gains(70.0, 2.0, 20.0, 2.0, 1e-3, defuzzification="centroid")
    edge = abs(float(fuzzy_delta_rho(2.0, 0.0, "centroid")))
    top = abs(float(fuzzy_delta_rho(2.0, 4.0, "centroid")))
    assert gc["output_gain"] == pytest.approx(22.0 / edge, rel=1e-14)
    assert gc["input_gain_s"] == pytest.approx(1.0 / (1e-3 * gc["output_gain"] * edge / 2),
                                               rel=1e-14)
    assert gc["input_gain_ds"] == pytest.approx(4.0 / (22.0 + gc["output_gain"] * top),
                                                rel=1e-14)
    c = FuzzySMC.design(MODEL, REF)
    st = c.settings()
    for key in g:
        assert st[key] == pytest.approx(g[key], rel=1e-15)
    assert st["lambda"] == 70.0 and st["rho"] == 2.0


# --- baselines ----------------------------------------------------------------------------
@pytest.mark.parametrize("t, th, dth", CASES)
@pytest.mark.parametrize("ff", [False, True])
def test_pd(t, th, dth, ff):
    c = PD(MODEL, REF, kp=12.0, kd=1.5, feedforward=ff)
    c.reset()
    y = meas(th, dth, delta=2e-3)
    e, de, ddr = errors(t, y)
    expected = (-(12.0 * e + 1.5 * de) + (MS * ddr if ff else 0.0)) / N
    assert c.step(t, y) == pytest.approx(expected, rel=RTOL)


@pytest.mark.parametrize("t, th, dth", CASES)
def test_computed_torque(t, th, dth):
    c = ComputedTorque(MODEL, REF, kp=400.0, kd=40.0)
    c.reset()
    y = meas(th, dth)
    e, de, ddr = errors(t, y)
    assert c.step(t, y) == pytest.approx(MS / N * (ddr - 40.0 * de - 400.0 * e), rel=RTOL)


def test_open_loop_zero_order_hold_table():
    c = OpenLoop([0.1, 0.2, 0.3], [1.0, -2.0, 3.0], MODEL)
    c.reset()
    y = meas(5.0, 5.0)  # ignored
    for t, tau in [(0.0, 0.0), (0.0999, 0.0), (0.1, 1.0), (0.15, 1.0), (0.19999, 1.0),
                   (0.2, -2.0), (0.25, -2.0), (0.3, 3.0), (10.0, 3.0)]:
        assert c.step(t, y) == tau, t


# --- composite ----------------------------------------------------------------------------
@pytest.mark.parametrize("fast_kind", ["lqr", "paper"])
def test_composite_is_slow_plus_fast(fast_kind):
    fast = FastFeedback.lqr(MODEL) if fast_kind == "lqr" else FastFeedback.from_gain(MODEL)
    slow = SMC(MODEL, REF, lam=70.0, gain=22.0)
    comp = Composite(slow, fast)
    sp = SingularPerturbation(MODEL)
    t = 0.37
    y = meas(0.2, 0.5, delta=4e-4, ddelta=-0.02, q=(0.003, -1e-4), dq=(0.05, 0.01))
    comp.reset()
    slow.reset()
    tau_s = slow.step(t, y)
    q_bar, delta_bar = sp.quasi_steady(tau_s)  # from the slow torque (eqs. 15-16)
    delta = y[0] / N - y[1]
    ddelta = y[4] / N - y[5]
    kc, eps = sp.k_c, sp.epsilon
    x_f = np.concatenate([kc * (y[2:4] - q_bar), eps * kc * y[6:8],
                          [kc * (delta - delta_bar), eps * kc * ddelta]])
    expected = tau_s - fast.gain_scaled @ x_f
    assert comp.step(t, y) == pytest.approx(expected, rel=1e-11)
    assert abs(expected - tau_s) > 1e-3 * abs(tau_s)  # the fast part is not negligible
    if fast_kind == "paper":
        np.testing.assert_array_equal(fast.gain_scaled[[0, 2, 4, 5]], PAPER_FAST_GAIN)


def test_composite_without_fast_is_the_slow_law():
    slow = ComputedTorque(MODEL, REF)
    comp = Composite(slow, None)
    y = meas(0.3, -0.2, delta=1e-3, q=(0.01, 0.0))
    comp.reset()
    slow.reset()
    assert comp.step(0.1, y) == slow.step(0.1, y)


def test_composite_at_quasi_steady_state_adds_nothing():
    """On the slow manifold (q = q_bar, delta = delta_bar, rates zero) tau_f = 0."""
    slow = PD(MODEL, REF, kp=10.0, kd=1.0)
    comp = Composite(slow, FastFeedback.lqr(MODEL))
    sp = SingularPerturbation(MODEL)
    t = 0.05
    y0 = meas(0.1, 0.0)
    slow.reset()
    tau_s = slow.step(t, y0)
    q_bar, delta_bar = sp.quasi_steady(tau_s)
    y = meas(0.1, 0.0, delta=delta_bar, q=tuple(q_bar))
    comp.reset()
    assert comp.step(t, y) == pytest.approx(tau_s, rel=1e-12)


# --- torque limit -------------------------------------------------------------------------
def test_torque_limit_saturates():
    t, y_hi, y_lo = 0.1, meas(2.0, 5.0), meas(-2.0, -5.0)
    free = SMC(MODEL, REF, lam=70.0, gain=22.0)
    lim = SMC(MODEL, REF, lam=70.0, gain=22.0, torque_limit=0.05)
    free.reset()
    lim.reset()
    assert free.step(t, y_hi) < -0.05 and free.step(t, y_lo) > 0.05
    assert lim.step(t, y_hi) == -0.05
    assert lim.step(t, y_lo) == 0.05
    wide = SMC(MODEL, REF, lam=70.0, gain=22.0, torque_limit=0.5)
    wide.reset()
    assert abs(free.step(t, y_hi)) > 0.5
    assert wide.step(t, y_hi) == -0.5
    y_small = meas(ref(t)[0] + 1e-5, ref(t)[1])
    assert abs(free.step(t, y_small)) < 0.5
    assert wide.step(t, y_small) == free.step(t, y_small)  # inside the limit: untouched
    # composite: the limit applies to slow + fast; it is inherited from the slow law
    comp = Composite(lim, FastFeedback.lqr(MODEL))
    comp.reset()
    y = meas(0.0, 0.0, delta=0.01)
    assert abs(comp.step(t, y)) == 0.05
    comp2 = Composite(SMC(MODEL, REF), FastFeedback.lqr(MODEL), torque_limit=0.2)
    comp2.reset()
    assert abs(comp2.step(t, y)) == 0.2
    assert comp2.torque_limit == 0.2


# --- bad settings -------------------------------------------------------------------------
BAD = [
    ("controller.lambda", lambda: SMC(MODEL, REF, lam=-1.0)),
    ("controller.lambda", lambda: SMC(MODEL, REF, lam=0.0)),
    ("controller.gain", lambda: SMC(MODEL, REF, gain=-2.0)),
    ("controller.boundary_layer", lambda: SMC(MODEL, REF, boundary_layer=-0.1)),
    ("controller.sample_time", lambda: SMC(MODEL, REF, sample_time=0.0)),
    ("controller.sample_time", lambda: PD(MODEL, REF, sample_time=float("nan"))),
    ("controller.torque_limit", lambda: SMC(MODEL, REF, torque_limit=-1.0)),
    ("controller.lambda", lambda: FuzzySMC(MODEL, REF, lam=-70.0)),
    ("controller.defuzzification", lambda: FuzzySMC(MODEL, REF, defuzzification="mom")),
    ("controller.interpretation", lambda: FuzzySMC(MODEL, REF, interpretation="gain")),
    ("controller.tnorm", lambda: FuzzySMC(MODEL, REF, tnorm="lukasiewicz")),
    ("controller.input_gain_s", lambda: FuzzySMC(MODEL, REF, input_gain_s=0.0)),
    ("controller.output_gain", lambda: FuzzySMC(MODEL, REF, output_gain=-1.0)),
    ("controller.rho", lambda: FuzzySMC(MODEL, REF, rho=-1.0)),
    ("controller.rho_max", lambda: FuzzySMC(MODEL, REF, rho_min=5.0, rho_max=1.0)),
    ("controller.adaptation_rate", lambda: FuzzySMC(MODEL, REF, adaptation_rate=-1.0)),
    ("controller.ds_filter", lambda: FuzzySMC(MODEL, REF, ds_filter=-1.0)),
    ("controller.kp", lambda: PD(MODEL, REF, kp=-1.0)),
    ("controller.kd", lambda: ComputedTorque(MODEL, REF, kd=float("inf"))),
    ("controller.torque_file", lambda: OpenLoop([0.0, 1.0], [1.0], MODEL)),
    ("controller.fast.gain", lambda: FastFeedback(MODEL, [1.0, 2.0, 3.0])),
    ("controller.fast.gain", lambda: FastFeedback.from_gain(MODEL, "mine")),
    ("controller.fast.Q", lambda: FastFeedback.lqr(MODEL, Q=(1.0, 2.0, 3.0))),
    ("controller.fast.Q", lambda: FastFeedback.lqr(MODEL, Q=(1.0, -2.0, 3.0, 4.0))),
    ("controller.fast.R", lambda: FastFeedback.lqr(MODEL, R=-1.0)),
]


@pytest.mark.parametrize("key, make", BAD, ids=[f"{k}-{i}" for i, (k, _) in enumerate(BAD)])
def test_bad_settings_raise_config_error(key, make):
    with pytest.raises(ConfigError) as info:
        make()
    msg = str(info.value)
    assert key in msg
    assert "\n" not in msg


def test_composite_design_errors():
    with pytest.raises(DesignError, match="built-in slow law"):
        Composite(Composite(SMC(MODEL, REF), None), None)
    with pytest.raises(DesignError, match="n_modes"):
        Composite(SMC(MODEL, REF), FastFeedback.lqr(ArmModel(n_modes=1)))
