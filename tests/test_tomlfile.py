"""settings.toml: what flexarm writes (tomli-w) reads back as the same settings."""

import math
import tomllib
from pathlib import Path

import pytest

from flexarm.io.files import jsonable
from flexarm.io.tomlfile import dumps_toml, load_toml
from flexarm.scenario import build, resolve

SCEN = Path(__file__).resolve().parents[1] / "scenarios"


def test_round_trip_of_awkward_values():
    data = {"title": 'a "quoted" \\ back\\slash,\nnew line\ttab, ü',
            "n": 3, "flag": False, "x": [1e-300, 1e300, 0.1, -0.0, 7500.0],
            "big": [float(i) for i in range(40)], "empty": [],
            "arm.tip_mass": 0.3,  # a key with a dot stays one key
            "inf": math.inf,
            "controller": {"type": "composite", "slow": {"lambda": 9.858983504070075},
                           "fast": {"Q": [100.0, 10.0], "deep": {"deeper": {"k": "v"}}}}}
    text = dumps_toml(data)
    assert tomllib.loads(text) == data
    assert text.index("[controller]") > text.index("flag = false")  # values before tables


def test_none_is_left_out_and_reads_back_as_the_default():
    text = dumps_toml({"a": 1, "b": None, "t": {"s_gain": None, "c": 2.0}})
    assert tomllib.loads(text) == {"a": 1, "t": {"c": 2.0}}
    with pytest.raises(ValueError, match="t.v holds a None"):
        dumps_toml({"t": {"v": [1.0, None]}})


@pytest.mark.parametrize("name", ["paper_rigid_fsmc", "retuned_flexible_composite",
                                  "openloop_bangbang"])
def test_resolved_settings_of_a_run_resolve_again_to_themselves(name):
    st = resolve(load_toml(SCEN / f"{name}.toml"), SCEN)
    build(st)  # fills the designed fuzzy gains in, as simulate does before writing
    text = dumps_toml(jsonable(st))
    # the fuzzy s_gain of the paper's design is None ("deadbeat"): once written as "",
    # which no longer resolved
    assert '= ""' not in text
    assert resolve(tomllib.loads(text)) == st
