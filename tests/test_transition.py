"""Planned transitions (flexarm.control.transition) and the move bound
(flexarm.control.move_bound): the smoothest hub path that leaves every design payload's
beam at rest, checked by integrations independent of the planner's own, and the
refusals of moves too short to plan, with their bounds."""

import re

import numpy as np
import pytest
import scipy.integrate
import scipy.optimize
from scipy.interpolate import BSpline

import flexarm as fa
from flexarm.control import feedforward as ff
from flexarm.control import move_bound as mb
from flexarm.control import transition as tr

P = fa.TABLE_I


@pytest.fixture(scope="module")
def model():
    return fa.ArmModel(P, 2)


def _payloads(model, lo, hi, k):
    return [model.with_params(tip_mass=float(m)) for m in tr.chebyshev_payloads(lo, hi, k)]


def _modal_end_state(model, path, T, t0=0.0, z0=None):
    """(q, dq)(T) of the hub-held *linear* beam under the path from (q, dq)(t0) = z0
    (default rest), by DOP853 (rtol 1e-11): an integration independent of the planner's
    first-order-hold propagation."""
    n = model.n_modes
    w = np.asarray(model.modes.omega)
    c = np.asarray(model.modal_c)
    h = np.asarray(model.modes.coupling)

    def f(t, z):
        a = path.jet(t, 2)[2, 0]
        return np.concatenate([z[n:], -h * a - c * z[n:] - w**2 * z[:n]])

    z0 = np.zeros(2 * n) if z0 is None else np.asarray(z0, float)
    sol = scipy.integrate.solve_ivp(f, (t0, T), z0, method="DOP853",
                                    rtol=1e-11, atol=1e-14, max_step=(T - t0) / 400)
    return sol.y[:, -1]


def test_rest_to_rest_plan_is_robust_over_the_payload_range(model):
    """Planned on the 5 Chebyshev payloads of 0.15-0.25 kg (the elastica beams), the
    1 rad move in 1 s leaves at most 0.01 mm of free tip vibration at any payload of the
    range when the hub follows it (measured 0.0047 mm on the linear beams), none at the
    design payloads, and needs 0.018 N m at the motor (the modal planner before it:
    0.07-0.085 N m); the path ends at the move's end, held."""
    models = _payloads(model, 0.15, 0.25, 5)
    plan = tr.rest_to_rest(models, 0.0, 1.0, 0.0, 1.0, nominal=model)
    assert max(plan.residual_tip) < tr.PLAN_TOLERANCE
    worst = 0.0
    for m in np.linspace(0.15, 0.25, 11):
        mm = model.with_params(tip_mass=float(m))
        z = ff.HubDrivenBeam(mm).run(plan.path, 0.0, 1.0, np.zeros(4)).z[-1]
        worst = max(worst, tr._tip_amplitude(mm, z))
    assert 1e-6 * 1e-3 < worst < 0.01e-3
    tab = ff.inverse_dynamics(model, plan.path, 2.0, 1e-3)
    assert tab.info["peak_torque_Nm"] < 0.05
    assert plan.path.jet(1.5, 1)[:, 0] == pytest.approx([1.0, 0.0], abs=1e-12)


def test_the_transition_keeps_the_end_jets():
    """C^4 at both ends of the transition: the planned piece's position and four
    derivatives equal the neighbouring paths' (to 1e-9 of each derivative's scale), a
    sine's jets at the join of a start from rest included."""
    m = fa.ArmModel(P, 2)
    sine = fa.Sine(1.0, 1.0)
    plan = tr.start_from_rest([m], sine)
    piece = plan.path.pieces[1]
    left = piece.jet(np.array([0.0, 1.0]), 4)
    rest = np.zeros(5)
    on_sine = ff.SinePath(1.0, 1.0).jet(1.0, 4)[:, 0]
    scale = (2 * np.pi) ** np.arange(5)
    assert np.all(np.abs(left[:, 0] - rest) <= 1e-9 * scale)
    assert np.all(np.abs(left[:, 1] - on_sine) <= 1e-9 * scale)


def test_linear_plan_leaves_the_design_payloads_at_rest_by_an_independent_integration():
    """On the linear beams (three payloads, n = 2, 2 % modal damping) the plan's path,
    integrated by DOP853 from its own jets, leaves every design payload within 1e-9 m of
    rest at the tip (the planner's tolerance is 1e-7 m; its own propagation is a
    first-order hold on a grid of 0.2 / omega_max)."""
    lin = fa.ArmModel(P.replace(modal_damping=0.02), 2, "linear")
    models = _payloads(lin, 0.15, 0.25, 3)
    plan = tr.rest_to_rest(models, 0.0, 0.5, 0.0, 1.2, nominal=lin)
    for m in models:
        z = _modal_end_state(m, plan.path, 1.2)
        assert tr._tip_amplitude(m, z) < 1e-9


@pytest.mark.long          # ~15 s of DOP853 at rtol 1e-11: make test-long
def test_a_transition_from_a_ringing_beam_stills_it_by_an_independent_integration():
    """A transition that starts with the beams already moving (``starts``: each design
    model's (q, dq) at ta, here ringing at 20-40 mm of tip) ends them at rest: integrated
    by DOP853 from those states along the planned path, every design payload is within
    1e-9 m of rest at the tip (planner tolerance 1e-7 m). The same path from rest leaves
    them ringing: the start states are what it cancels."""
    lin = fa.ArmModel(P.replace(modal_damping=0.02), 2, "linear")
    models = _payloads(lin, 0.15, 0.25, 3)
    starts = [np.array([0.02, -0.001, 0.1, 0.3]) * (1 + 0.2 * i) for i in range(3)]
    hold = ff.ConstantPath(0.0)
    zeros = [np.zeros(4)] * 3
    plan = tr.plan_transition(models, hold, ff.ConstantPath(0.5), 0.5, 1.7, zeros,
                              "test", nominal=lin, starts=starts)
    for m, z0 in zip(models, starts, strict=True):
        assert tr._tip_amplitude(m, z0) > 0.02
        z = _modal_end_state(m, plan.path, 1.7, 0.5, z0)
        assert tr._tip_amplitude(m, z) < 1e-9
        assert tr._tip_amplitude(m, _modal_end_state(m, plan.path, 1.7, 0.5)) > 1e-3


def test_the_plan_is_the_smoothest_path_that_meets_its_end_conditions():
    """Optimality by an independent construction: on the undamped linear one-mode beam the
    end conditions of every spline coefficient (hub position and rate, the mode's q and
    dq at T: Duhamel integrals by adaptive quadrature, not the planner's propagation),
    and any correction that keeps them (a random vector of their null space) raises
    int theta'''^2 dt: the plan is the minimum-jerk path."""
    lin = fa.ArmModel(P, 1, "linear")
    T = 1.0
    plan = tr.rest_to_rest([lin], 0.0, 1.0, 0.0, T, nominal=lin)
    piece = plan.path.pieces[1]
    knots = piece.knots
    nb = knots.size - tr.DEGREE - 1
    free = np.arange(tr.N_ZERO, nb - tr.N_ZERO)
    w = float(lin.modes.omega[0])
    inner = np.unique(knots)
    t = np.linspace(0.0, T, 4001)
    rows, accs = [], []
    for j in free:
        e = np.zeros(nb)
        e[j] = 1.0
        b = BSpline(knots, e, tr.DEGREE)
        sin = scipy.integrate.quad(lambda s, b=b: b(s) * np.sin(w * (T - s)), 0, T,
                                   points=inner[1:-1], limit=400)[0]
        cos = scipy.integrate.quad(lambda s, b=b: b(s) * np.cos(w * (T - s)), 0, T,
                                   points=inner[1:-1], limit=400)[0]
        rows.append([b.antiderivative(2)(T), b.antiderivative(1)(T), sin, cos])
        accs.append(b.derivative()(t))
    E = np.array(rows).T
    A = np.array(accs).T
    acc = plan.path.jet(t, 3)[3]
    wts = np.full(t.size, t[1] - t[0])
    wts[[0, -1]] *= 0.5

    def cost(a):
        return float(wts @ a**2)

    base = cost(acc)
    _, sv, vt = np.linalg.svd(E)
    null = vt[np.sum(sv > 1e-10 * sv[0]):]
    assert null.shape[0] == free.size - 4
    rng = np.random.default_rng(3)
    for _ in range(5):
        d = null.T @ rng.normal(size=null.shape[0])
        d *= 0.05 * np.sqrt(base / cost(A @ d))
        assert cost(acc + A @ d) > base


def test_a_move_too_short_for_its_payload_range_is_refused_with_its_bound(model):
    """1 rad in 0.7 s on 0.15-0.25 kg is refused in one line that names the duration,
    the reason (the hub would swing past a third of the first beam frequency) and the
    shortest move the planner makes; independently of that search, the full nonlinear
    plan 3 % above it succeeds and its own path keeps the hub under the stated speed."""
    models = _payloads(model, 0.15, 0.25, 5)
    with pytest.raises(fa.ConfigError) as err:
        tr.rest_to_rest(models, 0.0, 1.0, 0.0, 0.7, nominal=model)
    msg = str(err.value)
    assert "\n" not in msg
    assert msg.startswith("reference.move_duration = 0.7 s is too short")
    assert "a third of the first beam frequency" in msg
    T_min = float(re.search(r"the shortest move this planner makes is ([0-9.]+) s", msg)[1])
    assert 0.7 < T_min < 1.0
    plan = tr.rest_to_rest(models, 0.0, 1.0, 0.0, 1.03 * T_min, nominal=model)
    assert max(plan.residual_tip) < tr.PLAN_TOLERANCE
    t = np.linspace(0.0, 1.03 * T_min, 4001)
    speed = np.abs(plan.path.jet(t, 1)[1]).max()
    assert speed <= 1.05 * tr.SPEED_FRACTION * model.modes.omega[0]


def test_a_torque_the_move_cannot_have_is_refused_with_the_bound_of_any_path(model):
    """Given 0.01 N m, the 1 rad move in 1 s (the planner's path needs 0.018, the least
    any path needs is 0.0155: move_bound) is refused: the message gives both and the
    shortest move any path could make with 0.01 N m."""
    models = _payloads(model, 0.15, 0.25, 5)
    with pytest.raises(fa.ConfigError) as err:
        tr.rest_to_rest(models, 0.0, 1.0, 0.0, 1.0, nominal=model, torque=0.01)
    msg = str(err.value)
    assert re.search(r"needs 0\.01[78]\d? N m of motor torque, above the 0\.01 N m", msg)
    bound = float(re.search(r"any hub path needs at least ([0-9.]+) N m", msg)[1])
    assert bound == pytest.approx(0.0155, rel=0.02)
    assert "so no path can: the shortest that could is" in msg


def test_move_bound_is_bang_bang_on_a_stiff_arm():
    """With the beam 10^4 times stiffer (its modes far above 1/T) and no beam condition,
    the least peak torque of a rest-to-rest move is the rigid bang-bang's,
    4 M_s theta / (N T^2), to the grid (1/n of it)."""
    stiff = fa.ArmModel(P.replace(bending_stiffness=1e4 * P.bending_stiffness), 2)
    for T in (0.3, 1.0):
        peak = mb.least_peak_torque(stiff, [], 1.0, T, n=200)
        exact = 4 * stiff.slow_inertia / (P.gear_ratio * T**2)
        assert peak == pytest.approx(exact, rel=1e-2)


def _linear_beam_by_dop853(m, t, a):
    """The hub-held linear beam's states (q, dq) at the grid t under the piecewise-constant
    hub acceleration a, from rest, by DOP853 interval by interval (the acceleration is
    constant on each, so the integrator sees a smooth right-hand side)."""
    n = m.n_modes
    w, c, h = (np.asarray(v) for v in (m.modes.omega, m.modal_c, m.modes.coupling))
    Z = np.zeros((t.size, 2 * n))
    for j, aj in enumerate(a):
        def f(s, z, aj=aj):
            return np.concatenate([z[n:], -h * aj - c * z[n:] - w**2 * z[:n]])

        Z[j + 1] = scipy.integrate.solve_ivp(f, (t[j], t[j + 1]), Z[j], method="DOP853",
                                             rtol=1e-11, atol=1e-14).y[:, -1]
    return Z


def test_move_bound_path_is_feasible_by_an_independent_integration(model):
    """The LP's optimal hub acceleration (piecewise constant), integrated on each design
    payload's linear beam by DOP853, ends every beam at rest (tip within 1e-3 of the
    move's largest deflection) and its torque on the nominal (the middle payload),
    computed from that integration, peaks at the LP's value (to 2 %); and no planned path
    beats it."""
    models = _payloads(model, 0.15, 0.25, 3)
    T = 0.9
    peak, (t, a) = mb.least_peak_torque(model, models, 1.0, T, n=120, return_path=True)

    for m in models:
        n = m.n_modes
        w, c, h = (np.asarray(v) for v in (m.modes.omega, m.modal_c, m.modes.coupling))
        Z = _linear_beam_by_dop853(m, t, a)
        tips = np.abs(Z[:, :n] @ m.modes.tip).max()
        assert tr._tip_amplitude(m, Z[-1]) < 1e-3 * tips
        if m.params.tip_mass == model.params.tip_mass:
            # at each interior grid point the acceleration jumps: the torque on both sides
            q, dq = Z[1:-1, :n].T, Z[1:-1, n:].T
            react = h @ (w[:, None]**2 * q + c[:, None] * dq)
            J = model.slow_inertia - h @ h
            sides = [(J * a[1:] - react) / P.gear_ratio, (J * a[:-1] - react) / P.gear_ratio]
            assert np.abs(sides).max() == pytest.approx(peak, rel=0.02)
    lin = tr.linear_transition(models, ff.ConstantPath(0.0), ff.ConstantPath(1.0), 0.0, T,
                               model)
    assert lin.peak_torque(-lin.r0) >= peak


def test_a_move_no_path_can_make_within_the_speed_rule_is_refused_with_that_bound():
    """Issue 21's 1 rad in 1 s on a 0.9 m arm (Table I's section), payloads 0.15-0.25 kg:
    refused, and the message gives the least peak hub speed of *any* path that leaves
    the five design payloads at rest (move_bound.least_peak_speed, by duality an L1
    approximation) and the shortest move any path could make under the speed rule.
    Checked apart from that algebra:

    * its optimal (bang-bang) speed, integrated by DOP853 on each design payload's linear
      beam, moves the hub by 1 rad and leaves every beam at rest (tip within 1e-3 of the
      move's largest deflection);
    * the primal problem, a piecewise-constant hub acceleration on 160 and 320 intervals
      (its own LP), needs more speed, and less on the finer grid (weak duality: no path
      beats the bound; the grid's paths approach it, within 8 % and 4 %);
    * the planner's own path is no slower;
    * the shortest move is the bisection's: within the rule 0.5 % above it (the message
      rounds it to three digits), over it 3 % below (three times the bisection's 1 %)."""
    arm = fa.ArmModel(P.replace(length=0.9), 2)
    models = _payloads(arm, 0.15, 0.25, 5)
    with pytest.raises(fa.ConfigError) as err:
        tr.rest_to_rest(models, 0.0, 1.0, 0.0, 1.0, nominal=arm, torque=1.86)
    msg = str(err.value)
    assert "\n" not in msg
    bound = float(re.search(r"any hub path that leaves them at rest swings it at ([0-9.]+) "
                            r"rad/s or more", msg)[1])
    T_any = float(re.search(r"the shortest move that could is ([0-9.]+) s", msg)[1])
    planned = float(re.search(r"its planned path swings the hub at ([0-9.]+) rad/s", msg)[1])
    peak, (t, v) = mb.least_peak_speed(models, 1.0, 1.0, return_path=True)
    assert peak == pytest.approx(bound, rel=5e-3)      # the message's three digits
    assert np.abs(v).max() == pytest.approx(peak, rel=1e-12)
    # the speed, node i's value on its trapezoid cell, is constant between its changes:
    # integrate the beam there, in (q, p = dq + h v), which stays continuous where v jumps
    edges = np.concatenate([[t[0]], 0.5 * (t[1:] + t[:-1]), [t[-1]]])
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(v) != 0) + 1, [t.size]])
    for m in models:
        n = m.n_modes
        w, c, h = (np.asarray(x) for x in (m.modes.omega, m.modal_c, m.modes.coupling))
        z, hub, deflection = np.zeros(2 * n), 0.0, 0.0
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            ta, tb, vj = edges[a], edges[b], v[a]

            def f(s, y, vj=vj, n=n, w=w, c=c, h=h):
                dq = y[n:] - h * vj
                return np.concatenate([dq, -w**2 * y[:n] - c * dq])

            sol = scipy.integrate.solve_ivp(f, (ta, tb), z, method="DOP853", rtol=1e-11,
                                            atol=1e-14, dense_output=True)
            z = sol.y[:, -1]
            s = np.linspace(ta, tb, 20)
            deflection = max(deflection, np.abs(m.modes.tip @ sol.sol(s)[:n]).max())
            hub += vj * (tb - ta)
        # at rest once v returns to 0: dq = p
        assert tr._tip_amplitude(m, z) < 1e-3 * deflection
    assert hub == pytest.approx(1.0, rel=1e-3)
    primal = [_least_speed_on_a_grid(models, 1.0, 1.0, k) for k in (160, 320)]
    assert bound <= primal[1] <= primal[0]
    assert primal[0] <= 1.08 * bound and primal[1] <= 1.04 * bound
    assert planned >= bound
    limit = tr.SPEED_FRACTION * float(arm.modes.omega[0])
    assert bound > limit
    assert mb.least_peak_speed(models, 1.0, 1.005 * T_any) <= limit
    assert mb.least_peak_speed(models, 1.0, 0.97 * T_any) > limit


def _least_speed_on_a_grid(models, move, T, n):
    """The primal of least_peak_speed: the least peak speed over piecewise-constant hub
    accelerations on n intervals (the torque bound's equality rows), an LP of its own."""
    t = np.linspace(0.0, T, n + 1)
    A_eq, b_eq = mb._rest_constraints(models, move, T, t)
    speed = np.tril(np.ones((n, n))) * np.diff(t)[None, :]
    A_ub = np.vstack([np.hstack([speed, -np.ones((n, 1))]),
                      np.hstack([-speed, -np.ones((n, 1))])])
    res = scipy.optimize.linprog(np.r_[np.zeros(n), 1.0], A_ub=A_ub, b_ub=np.zeros(2 * n),
                                 A_eq=np.hstack([A_eq, np.zeros((A_eq.shape[0], 1))]),
                                 b_eq=b_eq, bounds=[(None, None)] * (n + 1), method="highs")
    assert res.status == 0
    return float(res.x[-1])
