"""Fixtures shared by several test modules."""

import json

import pytest


@pytest.fixture(scope="session")
def quick_reproduce(tmp_path_factory):
    """``flexarm reproduce --quick`` run once through the command line: (folder, metrics).

    The CLI test and the rig section's tests read the same run (about 10 s warm)."""
    from flexarm.cli import main

    out = tmp_path_factory.mktemp("reproduce") / "res"
    assert main(["reproduce", "--out", str(out), "--quick"]) == 0
    return out, json.loads((out / "metrics.json").read_text())
