"""The rig controller across the arm family of issue 21 (flexarm.reproduce.family): every
case, designed on its own arm's nominal model, meets the targets on flexarm's plant, or
is refused in one line with its physical reason and bound; each bound is confirmed here
by a computation of its own.

The cases run in two worker processes (the machine's two cores): some 2-3 minutes of
designs and runs in all, so the module is marked ``matrix`` and kept out of ``make test``;
``make test-long`` runs it, and so does CI."""

import math
import multiprocessing
import re
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

import flexarm as fa
from flexarm.control import feedforward as ff
from flexarm.control import move_bound as mb
from flexarm.control import transition as tr
from flexarm.control.design import RIG_TORQUE_LIMIT
from flexarm.reproduce.family import TARGETS, family_cases, run_case

pytestmark = [pytest.mark.slow, pytest.mark.matrix]


def _one(i):
    case = family_cases()[i]
    return run_case(case)


@pytest.fixture(scope="module")
def family():
    cases = family_cases()
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        for case, result in zip(cases, pool.map(_one, range(len(cases))), strict=True):
            case.result = result
    return cases


def test_every_case_meets_the_targets_or_is_refused_in_one_line(family):
    """At least 12 seeded draws besides the issue's table rows; none missed; every
    refusal one line naming the setting and a bound.  The design time (the issue's 60 s
    budget on a 2-core machine) is not asserted here: a wall clock on a shared machine
    is not a test (a clean-clone CI run with the other core busy took 96 s on the
    sequence draw that takes 51 s alone); ``examples/family_study.py`` reports it per
    case, and docs/rig.md gives the measured figures."""
    draws = [c for c in family if c.name.startswith("draw")]
    assert len(draws) >= 12
    for c in family:
        r = c.result
        assert r["status"] in ("met", "refused"), (c.name, r)
        if r["status"] == "refused":
            msg = r["reason"]
            assert "\n" not in msg
            assert re.search(r"^reference\.\w+ = ", msg), msg
            assert re.search(r"shortest [^;]* is [0-9.]+ s", msg), msg
        else:
            for mass, row in r["plants"].items():
                assert row["status"] == "ok"
                assert row["hub_deg"] <= TARGETS["hub_deg"], (c.name, mass, row)
                assert row["tv"] <= TARGETS["tv_per_s"]
    # the rows that this controller makes: designed and met
    met = {c.name for c in family if c.result["status"] == "met"}
    for name in ("slow sine", "tip mass 0.4 kg, paper's sine", "named arm, 1 rad in 1 s",
                 "named arm, sine 0.5 rad at 0.5 Hz", "modal damping 0.02, 1 rad in 1 s"):
        assert name in met


def _models(case):
    model = fa.ArmModel(case.params, 2)
    m = case.params.tip_mass
    return model, [model.with_params(tip_mass=float(p))
                   for p in tr.chebyshev_payloads(0.75 * m, 1.25 * m, 5)]


def test_a_refused_moves_shortest_duration_holds(family):
    """For every move refused as too short: 3 % above the duration the message gives, the
    nonlinear plan (not the linear search that found the bound) leaves every design
    payload within the planner's tolerance, with the hub under a third of the first beam
    frequency on the final path and the torque under the limit; 5 % below it the
    linear plan breaks the speed or the torque bound."""
    refused = [c for c in family if c.result["status"] == "refused"
               and "is too short" in c.result["reason"]]
    assert len(refused) >= 3
    for c in refused:
        T_min = float(re.search(r"the shortest move this planner makes is ([0-9.]+) s",
                                c.result["reason"])[1])
        model, models = _models(c)
        a, b = c.task.start, c.task.end
        avail = RIG_TORQUE_LIMIT - model.slow_inertia * 20.0 / \
            c.params.gear_ratio
        plan = tr.rest_to_rest(models, a, b, 0.0, 1.03 * T_min, nominal=model, torque=avail)
        assert max(plan.residual_tip) <= tr.PLAN_TOLERANCE
        t = np.linspace(0.0, 1.03 * T_min, 4001)
        speed = np.abs(plan.path.jet(t, 1)[1]).max()
        assert speed <= 1.05 * tr.SPEED_FRACTION * model.modes.omega[0]
        tab = ff.inverse_dynamics(model, plan.path, 1.03 * T_min + 0.2, 1e-3,
                                  torque_limit=None)
        assert tab.info["peak_torque_Nm"] <= avail
        lin = tr.linear_transition(models, ff.ConstantPath(a), ff.ConstantPath(b), 0.0,
                                   0.95 * T_min, model)
        assert not tr._move_limits(lin, model, avail)[3]


def _refused(family, clause):
    """(message, nominal model, design models, move, duration) of every refused case whose
    message has ``clause``; at least one must."""
    out = []
    for c in family:
        if c.result["status"] == "refused" and clause in c.result["reason"]:
            out.append((c.result["reason"], *_models(c), c.task.end - c.task.start,
                        c.task.move_duration))
    assert out, clause
    return out


def test_a_torque_bound_of_any_path_is_the_lps_at_a_finer_grid(family):
    """Where a refusal says that no hub path can make the move in its time, the least
    peak torque it quotes agrees with the LP on a grid 1.5 times finer (to 3 %: the grid's
    T/n), and the shortest duration it quotes is where the finer LP meets the torque the
    feedforward may use (to 3 %)."""
    for msg, model, models, d, T in _refused(family, "so no path can:"):
        bound = float(re.search(r"any hub path needs at least ([0-9.]+) N m", msg)[1])
        T_any = float(re.search(r"the shortest that could is ([0-9.]+) s", msg)[1])
        avail = float(re.search(r"above the ([0-9.]+) N m the feedforward may use", msg)[1])
        fine = mb.least_peak_torque(model, models, d, T, n=240)
        assert fine == pytest.approx(bound, rel=0.03)
        assert mb.least_peak_torque(model, models, d, 1.03 * T_any, n=240) <= avail
        assert mb.least_peak_torque(model, models, d, 0.97 * T_any, n=240) > avail
        assert math.isfinite(fine)


def test_a_speed_bound_of_any_path_holds_on_a_finer_grid(family):
    """Where a refusal gives the least peak hub speed of any path (move_bound's L1 dual),
    twice as many quadrature nodes give the same bound to its three digits; where it says
    no path can keep under the speed rule, the bound is over the rule and the shortest
    move it quotes is where the finer bound meets the rule (within the bisection's 1 %,
    taken as 3 %); where it does not say so, the bound is under the rule."""
    for msg, model, models, d, T in _refused(
            family, "any hub path that leaves them at rest swings it at"):
        bound = float(re.search(r"swings it at ([0-9.]+) rad/s or more", msg)[1])
        limit = tr.SPEED_FRACTION * float(model.modes.omega[0])
        assert mb.least_peak_speed(models, d, T, n=2000) == pytest.approx(bound, rel=5e-3)
        found = re.search(r"the shortest move that could is ([0-9.]+) s", msg)
        if found is None:
            assert bound <= limit
            continue
        T_any = float(found[1])
        assert bound > limit
        assert mb.least_peak_speed(models, d, 1.03 * T_any, n=2000) <= limit
        assert mb.least_peak_speed(models, d, 0.97 * T_any, n=2000) > limit
