"""The paper's 9-rule fuzzy table (section IV.A) against scikit-fuzzy.

Sets (``flexarm.control.kernel``): inputs N = trimf[-U, -U, 0], Z = [-U, 0, U], P = [0, U, U] with
U = 2 for s and 4 for ds; outputs NB..PB centred at linspace(-2, 2, 7), half width 2/3, the
edge sets truncated at the universe (NB = trimf[-2, -2, -4/3], PB = [4/3, 2, 2]).  Inputs
beyond the universes are saturated (skfuzzy's ``clip_to_bounds`` does the same).

Note: ``skfuzzy.control`` (0.5) needs networkx, which scikit-fuzzy does not declare; it
is imported only by the tests that use it.
"""

from __future__ import annotations

import numpy as np
import pytest
import skfuzzy as fuzz
from hypothesis import given, settings
from hypothesis import strategies as st

from flexarm import fuzzy_delta_rho

# skfuzzy 0.5 calls np.maximum(a, b, out) positionally, deprecated in NumPy 2
pytestmark = pytest.mark.filterwarnings(
    "ignore:Passing more than 2 positional arguments:DeprecationWarning")

S_U, DS_U, OUT_U = 2.0, 4.0, 2.0
OUT_NAMES = ["NB", "NM", "NS", "ZE", "PS", "PM", "PB"]
CENTRES = np.linspace(-OUT_U, OUT_U, 7)
HALF = 2.0 / 3.0
# paper rules R1..R9: (s set, ds set) -> output set
RULES = {("P", "P"): "NB", ("P", "Z"): "NM", ("P", "N"): "NS",
         ("Z", "P"): "NS", ("Z", "Z"): "ZE", ("Z", "N"): "PS",
         ("N", "P"): "PS", ("N", "Z"): "PM", ("N", "N"): "PB"}
GRID = np.linspace(-OUT_U, OUT_U, 401)  # flexarm's output grid

finite_s = st.floats(-3.0, 3.0, allow_nan=False)
finite_ds = st.floats(-6.0, 6.0, allow_nan=False)


def _nzp_sets(universe, u):
    return {"N": fuzz.trimf(universe, [-u, -u, 0.0]), "Z": fuzz.trimf(universe, [-u, 0.0, u]),
            "P": fuzz.trimf(universe, [0.0, u, u])}


def _out_sets(universe):
    sets = {}
    for k, name in enumerate(OUT_NAMES):
        lo = max(CENTRES[k] - HALF, -OUT_U) if k > 0 else -OUT_U
        hi = min(CENTRES[k] + HALF, OUT_U) if k < 6 else OUT_U
        sets[name] = fuzz.trimf(universe, [lo, CENTRES[k], hi])
    return sets


def _skfuzzy_system(out_points):
    # imported here so that only the skfuzzy.control tests need networkx
    from skfuzzy import control as ctrl

    s = ctrl.Antecedent(np.linspace(-S_U, S_U, 401), "s")
    ds = ctrl.Antecedent(np.linspace(-DS_U, DS_U, 801), "ds")
    out = ctrl.Consequent(np.linspace(-OUT_U, OUT_U, out_points), "out",
                          defuzzify_method="centroid")
    for var, u in ((s, S_U), (ds, DS_U)):
        for name, mf in _nzp_sets(var.universe, u).items():
            var[name] = mf
    for name, mf in _out_sets(out.universe).items():
        out[name] = mf
    rules = [ctrl.Rule(s[a] & ds[b], out[o]) for (a, b), o in RULES.items()]  # AND = fmin
    return ctrl.ControlSystemSimulation(ctrl.ControlSystem(rules)), out


@pytest.fixture(scope="module")
def sk401():
    return _skfuzzy_system(401)


@pytest.fixture(scope="module")
def sk4001():
    return _skfuzzy_system(4001)


def _sk_compute(system, s, ds):
    sim, out = system
    sim.input["s"] = s
    sim.input["ds"] = ds
    sim.compute()
    strengths = {name: term.membership_value[sim] for name, term in out.terms.items()}
    return sim.output["out"], strengths


def _firing(s, ds, tnorm=np.fmin):
    """Rule strengths with skfuzzy's interp_membership on the input universes."""
    su = np.linspace(-S_U, S_U, 401)
    du = np.linspace(-DS_U, DS_U, 801)
    s = float(np.clip(s, -S_U, S_U))
    ds = float(np.clip(ds, -DS_U, DS_U))
    ms = {k: fuzz.interp_membership(su, mf, s) for k, mf in _nzp_sets(su, S_U).items()}
    md = {k: fuzz.interp_membership(du, mf, ds) for k, mf in _nzp_sets(du, DS_U).items()}
    return {(a, b): tnorm(ms[a], md[b]) for (a, b) in RULES}


def _grid_mamdani(s, ds, tnorm=np.fmin, universe=GRID):
    """Mamdani with skfuzzy primitives on the sampled output universe (no upsampling):
    clip each output set by its (max) rule strength, max-aggregate, skfuzzy centroid."""
    w = _firing(s, ds, tnorm)
    sets = _out_sets(universe)
    agg = np.zeros_like(universe)
    for name in OUT_NAMES:
        strength = max(v for (a, b), v in w.items() if RULES[(a, b)] == name)
        agg = np.fmax(agg, np.fmin(strength, sets[name]))
    return fuzz.defuzz(universe, agg, "centroid")


# inputs on and beyond the universes, including set vertices and the saturation region
S_POINTS = [-2.7, -2.0, -1.3, -0.5, -0.01, 0.0, 0.37, 1.0, 1.999, 2.0, 3.0]
DS_POINTS = [-5.0, -4.0, -2.2, -1.0, 0.0, 0.25, 1.7, 3.9, 4.0, 6.0]


def test_centroid_equals_skfuzzy_mamdani_on_the_grid():
    """Same sets, rules, min AND, max aggregation and skfuzzy's exact piecewise-linear
    centroid on flexarm's 401-point universe: agreement to rounding (1e-12)."""
    worst = 0.0
    for s in S_POINTS:
        for ds in DS_POINTS:
            ref = _grid_mamdani(s, ds)
            got = float(fuzzy_delta_rho(s, ds, "centroid", "min"))
            worst = max(worst, abs(got - ref))
    assert worst < 1e-12


@settings(max_examples=300, deadline=None)
@given(finite_s, finite_ds)
def test_centroid_equals_skfuzzy_mamdani_on_the_grid_hypothesis(s, ds):
    assert float(fuzzy_delta_rho(s, ds, "centroid", "min")) == pytest.approx(
        _grid_mamdani(s, ds), abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(finite_s, finite_ds)
def test_product_tnorm_centroid_equals_skfuzzy_primitives(s, ds):
    assert float(fuzzy_delta_rho(s, ds, "centroid", "product")) == pytest.approx(
        _grid_mamdani(s, ds, tnorm=np.multiply), abs=1e-12)


def test_centroid_against_skfuzzy_control(sk401, sk4001):
    """The full ``skfuzzy.control`` system.  skfuzzy 0.5 inserts each set's cut points
    into the output universe before the centroid, flexarm samples the aggregate on its
    grid only, so they differ by the O(h^2) sampling error of the clipped corners and
    of the set vertices off the grid (h = 0.01: measured max 1.3e-4 over 2000 random
    inputs; asserted 5e-4, 1.25e-4 of the output range 4; a wrong rule or set gives
    errors of order 0.1).  Both converge to the same continuous centroid: on 4001 points
    the difference falls ~100-fold (measured 1.1e-6 on these points; asserted 5e-6).  The
    rule strengths skfuzzy fires are the same as flexarm's (1e-12)."""
    rng = np.random.default_rng(1)
    pts = [(s, ds) for s in S_POINTS[::2] for ds in DS_POINTS[::2]]
    pts += [(rng.uniform(-2.5, 2.5), rng.uniform(-5.0, 5.0)) for _ in range(40)]
    err401 = err4001 = 0.0
    for s, ds in pts:
        out, strengths = _sk_compute(sk401, s, ds)
        err401 = max(err401, abs(out - float(fuzzy_delta_rho(s, ds, "centroid", "min"))))
        w = _firing(s, ds)
        for name in OUT_NAMES:
            expected = max(v for k, v in w.items() if RULES[k] == name)
            assert strengths[name] == pytest.approx(expected, abs=1e-12)
        out4, _ = _sk_compute(sk4001, s, ds)
        err4001 = max(err4001, abs(out4 - float(fuzzy_delta_rho(s, ds, "centroid", "min",
                                                                   grid_points=4001))))
    assert err401 < 5e-4
    assert err4001 < 5e-6
    assert err4001 < err401 / 10


@settings(max_examples=40, deadline=None)
@given(finite_s, finite_ds)
def test_centroid_against_skfuzzy_control_hypothesis(sk401, s, ds):
    out, _ = _sk_compute(sk401, s, ds)
    assert float(fuzzy_delta_rho(s, ds, "centroid", "min")) == pytest.approx(out, abs=5e-4)


def _eq25(s, ds, tnorm=np.fmin):
    """Paper eq. 25: sum_i x_i mu_i / sum_i mu_i over the 9 rules (x_i = set centre)."""
    w = _firing(s, ds, tnorm)
    num = sum(v * CENTRES[OUT_NAMES.index(RULES[k])] for k, v in w.items())
    return num / sum(w.values())


@settings(max_examples=300, deadline=None)
@given(finite_s, finite_ds)
def test_weighted_average_is_eq_25(s, ds):
    assert float(fuzzy_delta_rho(s, ds, "weighted_average", "min")) == pytest.approx(
        _eq25(s, ds), abs=1e-13)
    assert float(fuzzy_delta_rho(s, ds, "weighted_average", "product")) == pytest.approx(
        _eq25(s, ds, np.multiply), abs=1e-13)


def test_weighted_average_grid_values():
    for s in S_POINTS:
        for ds in DS_POINTS:
            assert float(fuzzy_delta_rho(s, ds)) == pytest.approx(_eq25(s, ds), abs=1e-13)
    # a worked case: s = 1 (Z 0.5, P 0.5), ds = -1 (N 0.25, Z 0.75)
    # rules fire: (Z,N)->PS 0.25, (Z,Z)->ZE 0.5, (P,N)->NS 0.25, (P,Z)->NM 0.5
    hand = (0.25 * 2 / 3 + 0.5 * 0 + 0.25 * (-2 / 3) + 0.5 * (-4 / 3)) / 1.5
    assert float(fuzzy_delta_rho(1.0, -1.0)) == pytest.approx(hand, abs=1e-15)


@pytest.mark.parametrize("defuzz", ["weighted_average", "centroid"])
@pytest.mark.parametrize("tnorm", ["min", "product"])
@settings(max_examples=100, deadline=None)
@given(s=finite_s, ds=finite_ds)
def test_odd_symmetry(defuzz, tnorm, s, ds):
    """The table is odd in (s, ds); the grid is symmetric to rounding (1e-13)."""
    a = float(fuzzy_delta_rho(s, ds, defuzz, tnorm))
    b = float(fuzzy_delta_rho(-s, -ds, defuzz, tnorm))
    assert a == pytest.approx(-b, abs=1e-13)


def test_special_values():
    # R5 alone at the origin: ZE, zero output
    assert float(fuzzy_delta_rho(0.0, 0.0)) == 0.0
    assert abs(float(fuzzy_delta_rho(0.0, 0.0, "centroid"))) < 1e-14
    # (2, 0): R2 alone, NM; weighted average gives its centre -4/3
    assert float(fuzzy_delta_rho(2.0, 0.0)) == pytest.approx(-4.0 / 3.0, abs=1e-15)
    # centroid of the whole NM triangle: -4/3 up to the grid sampling (vertex off grid)
    assert float(fuzzy_delta_rho(2.0, 0.0, "centroid")) == pytest.approx(-4.0 / 3.0, abs=1e-4)
    # corner (2, 4): R1 alone, NB; weighted average reaches -2, the centroid only that of
    # the truncated NB triangle [-2, -4/3], -2 + (2/3)/3 = -16/9
    assert float(fuzzy_delta_rho(2.0, 4.0)) == pytest.approx(-2.0, abs=1e-15)
    assert float(fuzzy_delta_rho(2.0, 4.0, "centroid")) == pytest.approx(-16.0 / 9.0, abs=1e-4)
    # saturation: beyond the universe nothing changes
    assert float(fuzzy_delta_rho(7.0, 9.0, "centroid")) == float(
        fuzzy_delta_rho(2.0, 4.0, "centroid"))


def test_centroid_never_reaches_the_universe_edge():
    g = np.linspace(-3.0, 3.0, 121)
    S, D = np.meshgrid(g, 2.0 * g)
    cen = fuzzy_delta_rho(S, D, "centroid")
    wav = fuzzy_delta_rho(S, D, "weighted_average")
    assert np.abs(cen).max() < 16.0 / 9.0 + 1e-6
    assert np.abs(cen).max() == pytest.approx(16.0 / 9.0, abs=1e-4)
    assert np.abs(wav).max() == pytest.approx(2.0, abs=1e-15)
    assert np.all(np.abs(wav) <= 2.0)
