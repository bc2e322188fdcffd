"""Fixtures shared by several test modules."""

import json
import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _fresh_design_cache(tmp_path_factory):
    """Every design is computed in the test session, not read from the user's cache
    (flexarm._design_cache); the subprocesses the tests start inherit the folder."""
    old = os.environ.get("FLEXARM_CACHE_DIR")
    os.environ["FLEXARM_CACHE_DIR"] = str(tmp_path_factory.mktemp("design-cache"))
    yield
    if old is None:
        os.environ.pop("FLEXARM_CACHE_DIR", None)
    else:
        os.environ["FLEXARM_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def quick_reproduce(tmp_path_factory):
    """``flexarm reproduce --quick`` run once through the command line: (folder, metrics).

    The CLI test and the rig section's tests read the same run (about 10 s warm)."""
    from flexarm.cli import main

    out = tmp_path_factory.mktemp("reproduce") / "res"
    assert main(["reproduce", "--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "metrics.json").read_text())
