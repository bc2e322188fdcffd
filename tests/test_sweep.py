"""Sweeps: definitions, the nominal controller model, the store, kill + resume, Dask.

Every sweep here uses a fast scenario (rigid plant, one mode, 0.5-1 s) so that the whole
file runs in well under a minute on two cores.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flexarm.cli import main
from flexarm.errors import ConfigError
from flexarm.io.tomlfile import load_toml
from flexarm.scenario import build, resolve
from flexarm.sweep import (
    Sample,
    SweepDefinition,
    Vary,
    parse_sample,
    parse_vary,
    plan_sweep,
    run_point,
    run_sweep,
)
from flexarm.sweep.execute import DIED, LocalPool
from flexarm.sweep.progress import Progress
from flexarm.sweep.store import Store

FSMC = """
title = "fast sweep test: fuzzy SMC on the rigid arm"
[model]
n_modes = 1
[controller]
type = "fsmc"
lambda = 70.0
sample_time = 0.001
[reference]
type = "sine"
[disturbance]
amplitude = 20.0
[simulation]
plant = "rigid"
duration = 0.5
"""

PD_MOVE = """
title = "fast sweep test: PD rest-to-rest move on the rigid arm"
[model]
n_modes = 1
[controller]
type = "pd"
kp = 10.0
kd = 1.0
sample_time = 0.001
[reference]
type = "quintic"
start = 0.0
end = 0.5
move_duration = 0.3
[simulation]
plant = "rigid"
duration = 1.0
"""

MC = ["disturbance.amplitude=uniform(0,40)"]


@pytest.fixture(scope="module")
def scenarios(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenarios")
    (d / "fsmc.toml").write_text(FSMC)
    (d / "pd_move.toml").write_text(PD_MOVE)
    return d


def _rows(path) -> dict:
    """index -> (params, status, error, metrics) of a store, read-only."""
    with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as c:
        cur = c.execute("SELECT idx, params, status, error, metrics FROM runs ORDER BY idx")
        return {i: (json.loads(p), s, e, json.loads(m)) for i, p, s, e, m in cur}


def _count(path) -> int:
    if not Path(path).exists():
        return 0
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0) as c:
            return c.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:  # created but its tables not yet committed
        return 0


# --- definitions ---------------------------------------------------------------------------

def test_parse_options():
    assert parse_vary("arm.tip_mass=0.1:0.3:5") == Vary("arm.tip_mass", 0.1, 0.3, 5)
    assert parse_vary(" controller.slow.lambda = 50 : 90 : 3 ") == \
        Vary("controller.slow.lambda", 50.0, 90.0, 3)
    assert parse_sample("arm.gear_stiffness=normal(7.5e3,500)") == \
        Sample("arm.gear_stiffness", "normal", 7500.0, 500.0)
    assert parse_sample("disturbance.amplitude=uniform(-1,2)").dist == "uniform"
    for bad in ("arm.tip_mass=0.1:0.3", "tip_mass=0:1:3", "arm.tip_mass=1:0.5:1",
                "arm.tip_mass=0:1:0", "arm.tip_mass=a:b:3"):
        with pytest.raises(ConfigError, match="--vary"):
            parse_vary(bad)
    for bad in ("arm.tip_mass=gauss(0,1)", "arm.tip_mass=uniform(2,1)",
                "arm.tip_mass=normal(0.2,-0.1)", "arm.tip_mass=uniform(1)"):
        with pytest.raises(ConfigError, match="--sample"):
            parse_sample(bad)


def test_same_seed_same_samples_and_grid_layout(scenarios):
    s = scenarios / "fsmc.toml"
    a = plan_sweep(s, ["arm.tip_mass=0.1:0.3:3"], MC, samples=4, seed=11)
    b = plan_sweep(s, ["arm.tip_mass=0.1:0.3:3"], MC, samples=4, seed=11)
    c = plan_sweep(s, ["arm.tip_mass=0.1:0.3:3"], MC, samples=4, seed=12)
    assert a.n_points == 12 and a.hash == b.hash != c.hash
    assert a.draws == b.draws and a.draws != c.draws
    expect = np.random.default_rng(11).uniform(0, 40, 4)
    assert np.allclose([r[0] for r in a.draws], expect)
    # grid-major: the 4 draws of each grid value are consecutive, the same at each
    pts = [a.params(i) for i in range(12)]
    assert [p["arm.tip_mass"] for p in pts[:4]] == [0.1] * 4
    assert pytest.approx(pts[4]["arm.tip_mass"]) == 0.2
    assert [p["disturbance.amplitude"] for p in pts[:4]] == \
        [p["disturbance.amplitude"] for p in pts[8:]]
    n = plan_sweep(s, ["model.n_modes=1:3:3"])
    assert [n.params(i)["model.n_modes"] for i in range(3)] == [1, 2, 3]


def test_plant_varies_while_controller_keeps_nominal_model(scenarios):
    plan = plan_sweep(scenarios / "fsmc.toml", ["arm.tip_mass=0.4:0.4:1"])
    settings = resolve(plan.job(0)["raw"], plan.base_dir)
    assert settings["arm"]["tip_mass"] == 0.4
    assert settings["controller"]["model"]["tip_mass"] == 0.2  # Table I
    sc = build(settings)
    assert sc.model.params.tip_mass == 0.4
    assert sc.controller_model.params.tip_mass == 0.2
    # the controller's own model is a controller setting: varying it changes the controller
    plan = plan_sweep(scenarios / "fsmc.toml", ["controller.model.tip_mass=0.4:0.4:1"])
    sc = build(resolve(plan.job(0)["raw"], plan.base_dir))
    assert sc.model.params.tip_mass == 0.2
    assert sc.controller_model.params.tip_mass == 0.4


def _plain_raw(path, params: dict) -> dict:
    """The scenario at ``path`` with ``params`` written into it, as a user would."""
    raw = load_toml(path)
    for key, value in params.items():
        *tables, last = key.split(".")
        d = raw
        for t in tables:
            d = d.setdefault(t, {})
        d[last] = value
    return raw


def test_redesign_designs_the_controller_on_each_points_arm(tmp_path):
    # a key the scenario sets under [controller.model] stays as set, the others follow [arm]
    s = tmp_path / "fixed_gear.toml"
    s.write_text(FSMC + "[controller.model]\ngear_stiffness = 9000.0\n")
    vary = ["arm.tip_mass=0.1:0.3:3", "arm.gear_stiffness=6000:8000:2"]
    kept = plan_sweep(s, vary)
    new = plan_sweep(s, vary, redesign=True)
    assert not kept.redesign and new.redesign and kept.hash != new.hash
    assert kept.n_points == new.n_points == 6
    for i in range(6):
        p = new.params(i)
        assert kept.params(i) == p
        settings = resolve(new.job(i)["raw"], new.base_dir)
        # exactly the scenario with the point's values written into it
        assert settings == resolve(_plain_raw(s, p), s.parent)
        sc = build(settings)
        assert sc.model.params.tip_mass == p["arm.tip_mass"]
        assert sc.controller_model.params.tip_mass == p["arm.tip_mass"]
        assert sc.model.params.gear_stiffness == p["arm.gear_stiffness"]
        assert sc.controller_model.params.gear_stiffness == 9000.0
        sc = build(resolve(kept.job(i)["raw"], kept.base_dir))
        assert sc.model.params.tip_mass == p["arm.tip_mass"]
        assert sc.controller_model.params.tip_mass == 0.2  # the nominal arm (Table I)
        assert sc.controller_model.params.gear_stiffness == 9000.0
    # nothing varied that changes the design: allowed, and the same points as without it
    a = plan_sweep(s, ["disturbance.amplitude=0:40:3"], redesign=True)
    b = plan_sweep(s, ["disturbance.amplitude=0:40:3"])
    assert [a.job(i)["raw"] for i in range(3)] == [b.job(i)["raw"] for i in range(3)]
    with pytest.raises(ConfigError, match="redesign = 'yes' is out of range: allowed true "
                       "or false"):
        plan_sweep(s, vary, redesign="yes")


@pytest.mark.long      # ~50 s: three designs and two sweeps (make test-long; CI runs it)
def test_redesign_runs_each_point_on_its_own_design(scenarios, tmp_path, capsys):
    s = scenarios / "fsmc.toml"
    vary = "arm.tip_mass=0.1:0.3:3"
    rc = main(["sweep", str(s), "--out", str(tmp_path / "new"), "--vary", vary,
               "--redesign", "--workers", "0"])
    assert rc == 0, capsys.readouterr().err
    run_sweep(plan_sweep(s, [vary]), tmp_path / "kept", workers=0, stream=io.StringIO())
    new, kept = _rows(tmp_path / "new" / "results.sqlite"), _rows(tmp_path / "kept" /
                                                                 "results.sqlite")
    masses = [new[i][0]["arm.tip_mass"] for i in range(3)]
    assert masses == pytest.approx([0.1, 0.2, 0.3])
    for i, m in enumerate(masses):
        # each stored run is the plain scenario at that tip mass, its controller designed
        # on it
        plain = run_point({"index": i, "raw": _plain_raw(s, {"arm.tip_mass": m}),
                           "base_dir": str(s.parent)})
        assert new[i][1] == "ok" and new[i][3] == plain["metrics"]
    # the rigid plant under a controller designed on its own arm tracks alike at every
    # payload; the nominal controller does not (except at the nominal payload)
    err = [r[3]["max_abs_error_deg"] for r in (new[0], new[1], new[2])]
    assert err[0] == err[1] == err[2]
    assert kept[1][3] == new[1][3]
    assert kept[0][3]["max_abs_error_deg"] > 2 * err[0]
    assert kept[2][3]["max_abs_error_deg"] < 0.5 * err[2]
    assert "was redesigned at every point" in (tmp_path / "new" / "summary.md").read_text()
    text = (tmp_path / "kept" / "summary.md").read_text()
    assert "the controller keeps the nominal model" in text and "redesigned" not in text
    # the worst cases carry the model each point was designed on, and rerun it
    for folder, redesigned in (("new", True), ("kept", False)):
        cases = sorted((tmp_path / folder / "worst").glob("case_*.toml"))
        assert cases
        for case in cases:
            i = int(case.stem[len("case_"):])
            m = masses[i]
            raw = load_toml(case)
            assert raw["arm"]["tip_mass"] == m
            assert raw["controller"]["model"]["tip_mass"] == (m if redesigned else 0.2)
            assert ("designed afresh" in raw["description"]) == redesigned
    case = sorted((tmp_path / "new" / "worst").glob("case_*.toml"))[0]
    i = int(case.stem[len("case_"):])
    assert main(["simulate", str(case), "--out", str(tmp_path / "rerun")]) == 0
    again = json.loads((tmp_path / "rerun" / "metrics.json").read_text())
    assert again["max_abs_error_deg"] == pytest.approx(new[i][3]["max_abs_error_deg"],
                                                       rel=1e-12)


def test_redesign_is_part_of_the_definition_and_resume_checks_it(scenarios, tmp_path,
                                                                 capsys):
    s = scenarios / "fsmc.toml"
    plan = plan_sweep(s, ["arm.tip_mass=0.1:0.3:2"], redesign=True)
    d = plan.definition
    assert d.to_dict()["redesign"] is True
    assert SweepDefinition.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    # without the option a definition hashes as before the option existed, so folders
    # written then still resume; an old definition (no field) reads as without it
    off = plan_sweep(s, ["arm.tip_mass=0.1:0.3:2"]).definition
    old = {k: v for k, v in off.to_dict().items() if k != "redesign"}
    text = json.dumps(old, sort_keys=True, separators=(",", ":"))
    assert off.hash == hashlib.sha256(text.encode()).hexdigest() != d.hash
    assert SweepDefinition.from_dict(old) == off and not off.redesign
    assert off.differences(d) == ["--redesign"]
    with pytest.raises(TypeError, match="redesign"):
        SweepDefinition.from_dict({**old, "redesign": "yes"})

    args = ["sweep", str(s), "--vary", "arm.tip_mass=0.1:0.3:2", "--workers", "0"]
    for made, other in (([], ["--redesign"]), (["--redesign"], [])):
        out = tmp_path / f"made{len(made)}"
        assert main([*args, "--out", str(out), *made]) == 0
        stored = json.loads((out / "sweep.json").read_text())
        assert stored["definition"]["redesign"] is bool(made)
        before = (out / "sweep.json").read_text(), _rows(out / "results.sqlite")
        capsys.readouterr()
        assert main([*args, "--out", str(out), *other, "--resume"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("flexarm: error: ")
        assert "holds another sweep: --redesign differ(s) from this command" in err
        assert ((out / "sweep.json").read_text(), _rows(out / "results.sqlite")) == before
        assert main([*args, "--out", str(out), *made, "--resume"]) == 0
    # a folder made before --redesign existed: its sweep.json has no such field
    out = tmp_path / "made0"
    stored = json.loads((out / "sweep.json").read_text())
    del stored["definition"]["redesign"]
    (out / "sweep.json").write_text(json.dumps(stored))
    again = run_sweep(plan_sweep(s, ["arm.tip_mass=0.1:0.3:2"]), out, workers=0, resume=True,
                      stream=io.StringIO(), summary=False)
    assert again.ran == 0 and again.complete
    with pytest.raises(ConfigError, match="--redesign differ"):
        run_sweep(plan, out, workers=0, resume=True, stream=io.StringIO())
    # the flag takes no value: argparse's one line, exit code 2
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main([*args, "--out", str(tmp_path / "x"), "--redesign=yes"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--redesign" in err and not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, message", [
    (["--vary", "arm.tip_mass=-1:0.3:3"], "arm.tip_mass = -1 is out of range"),
    (["--vary", "arm.tip_masss=0:1:2"], "arm.tip_masss is not a known arm parameter"),
    (["--vary", "reference.start=0:1:2"], "reference.start is not used by this scenario"),
    (["--sample", "arm.tip_mass=beta(1,2)"], "--sample"),
    (["--vary", "controller.lambda=1:2:2", "--seed", "3"], "--seed needs"),
    (["--vary", "arm.tip_mass=0:1:2", "--vary", "arm.tip_mass=0:1:2"], "varied twice"),
    ([], "nothing to sweep"),
    (["--vary", "arm.tip_mass=0:1:2", "--workers", "-2"], "--workers"),
    (["--vary", "arm.tip_mass=0:1:2", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
     "--workers is for local workers"),
])
def test_bad_command_line_is_one_line_and_writes_nothing(scenarios, tmp_path, capsys, args,
                                                         message):
    out = tmp_path / "out"
    rc = main(["sweep", str(scenarios / "fsmc.toml"), "--out", str(out), *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("flexarm: error: ") and message in err
    assert not out.exists()


# --- running -------------------------------------------------------------------------------

def test_failures_are_recorded_and_the_summary_names_the_worst(scenarios, tmp_path, capsys):
    out = tmp_path / "pd"
    # kd beyond ~800 makes the sampled PD loop unstable; tip masses drawn below 0 are
    # refused by the schema: the sweep records both and goes on
    rc = main(["sweep", str(scenarios / "pd_move.toml"), "--out", str(out), "--vary",
               "controller.kd=100:1700:3", "--sample", "arm.tip_mass=normal(0.05,0.1)",
               "--samples", "4", "--seed", "3", "--workers", "0"])
    assert rc == 0
    rows = _rows(out / "results.sqlite")
    assert sorted(rows) == list(range(12))
    status = {i: r[1] for i, r in rows.items()}
    assert {"ok", "diverged", "error"} <= set(status.values())
    for _i, (params, st, error, metrics) in rows.items():
        if st == "error":
            assert "arm.tip_mass" in error and params["arm.tip_mass"] < 0 and metrics == {}
        elif st == "diverged":
            assert "diverged" in error and params["controller.kd"] > 800
        else:
            assert error is None and metrics["max_abs_error_deg"] >= 0
            assert metrics["rest_to_rest"]["residual_tip_mm"] is not None
    summary = (out / "summary.md").read_text()
    for text in ("plots/scatter_controller.kd.png", "plots/histograms.png", "Worst cases",
                 "residual_tip_mm", "max_abs_torque_Nm", "| diverged |"):
        assert text in summary
    for name in ("plots/scatter_controller.kd.png", "plots/scatter_arm.tip_mass.png",
                 "plots/histograms.png", "results.csv"):
        assert (out / name).stat().st_size > 0
    # the worst tracking error is written as a scenario that flexarm simulate reruns
    ok = {i: r for i, r in rows.items() if r[1] == "ok"}
    worst = max(ok, key=lambda i: ok[i][3]["max_abs_error_deg"])
    case = out / "worst" / f"case_{worst}.toml"
    assert case.exists()
    capsys.readouterr()
    assert main(["simulate", str(case), "--out", str(tmp_path / "rerun")]) == 0
    again = json.loads((tmp_path / "rerun" / "metrics.json").read_text())
    assert again["max_abs_error_deg"] == pytest.approx(ok[worst][3]["max_abs_error_deg"],
                                                       rel=1e-12)
    diverged = [i for i, s in status.items() if s == "diverged"]
    assert (out / "worst" / f"case_{diverged[0]}.toml").exists()


def test_an_existing_sweep_is_not_overwritten_and_resume_checks_the_definition(scenarios,
                                                                                tmp_path):
    s = scenarios / "fsmc.toml"
    out = tmp_path / "s"
    plan = plan_sweep(s, [], MC, samples=3, seed=1)
    first = run_sweep(plan, out, workers=0, stream=io.StringIO(), summary=False)
    assert first.complete and first.ran == 3
    before = (out / "sweep.json").read_text(), _rows(out / "results.sqlite")
    with pytest.raises(ConfigError, match="already holds a sweep; add --resume"):
        run_sweep(plan, out, workers=0, stream=io.StringIO())
    other = plan_sweep(s, [], MC, samples=3, seed=2)
    with pytest.raises(ConfigError, match="holds another sweep: --seed differ"):
        run_sweep(other, out, workers=0, resume=True, stream=io.StringIO())
    assert ((out / "sweep.json").read_text(), _rows(out / "results.sqlite")) == before
    again = run_sweep(plan_sweep(s, [], MC, samples=3, seed=1), out, workers=0, resume=True,
                      stream=io.StringIO(), summary=False)
    assert again.ran == 0 and again.complete
    with pytest.raises(ConfigError, match="holds the results of another sweep"):
        Store(out / "results.sqlite", "0" * 64)


def test_kill_at_any_moment_then_resume(scenarios, tmp_path, capsys):
    """SIGKILL a running sweep, resume it: every point once, the same results as a clean run.

    The kill leaves no lock and no worker behind.
    """
    import psutil

    # enough work that the sweep is still running when it is killed: at 0.5 s a rigid
    # run takes about 1 ms, and 40 of them could finish between the poll and the kill
    n = 200
    scenario = tmp_path / "fsmc_long.toml"
    scenario.write_text(FSMC.replace("duration = 0.5", "duration = 3.0"))
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "flexarm.cli", "sweep", str(scenario), "--out", str(out),
           "--sample", MC[0], "--samples", str(n), "--seed", "7", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    db = out / "results.sqlite"
    try:
        deadline = time.monotonic() + 90
        while _count(db) < 5:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the sweep stored nothing in 90 s"
            time.sleep(0.01)
        # while it runs, a second sweep process in the same folder is refused
        plan = plan_sweep(scenario, [], MC, samples=n, seed=7)
        with pytest.raises(ConfigError, match="in use by another flexarm sweep"):
            run_sweep(plan, out, workers=0, resume=True, stream=io.StringIO())
        workers = psutil.Process(proc.pid).children()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        killed = _count(db)
        assert 5 <= killed < n, "the sweep finished before it could be killed"
        # its workers notice that their parent is gone and exit
        deadline = time.monotonic() + 10
        while any(w.is_running() and w.status() != psutil.STATUS_ZOMBIE for w in workers):
            assert time.monotonic() < deadline, "workers outlived the killed sweep"
            time.sleep(0.1)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # only this test's sweep and its workers
        except ProcessLookupError:
            pass
        proc.stderr.close()
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    # the same command with --resume (in this process, to keep the test quick)
    capsys.readouterr()
    assert main(cmd[3:-2] + ["--workers", "0", "--resume"]) == 0
    assert f"{n} points ({n} ok, 0 diverged, 0 error); {n - killed} run now" in \
        capsys.readouterr().out
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
        idx = [r[0] for r in c.execute("SELECT idx FROM runs")]
    assert sorted(idx) == list(range(n))  # none lost, none twice
    resumed = _rows(db)
    clean = tmp_path / "clean"
    run_sweep(plan, clean, workers=0, stream=io.StringIO(), summary=False)
    assert resumed == _rows(clean / "results.sqlite")


class _KillsItsWorker:
    """A job whose unpickling ends the worker process, like a crash in compiled code."""

    def __reduce__(self):
        return os._exit, (9,)


def test_a_dying_worker_costs_only_its_own_point():
    # the points in flight with the one that kills its worker are run again alone and
    # get their results (the killer is last so that no third pool has to start)
    results, failures = {}, {}
    jobs = {i: ({"index": i} if i != 5 else _KillsItsWorker()) for i in range(6)}
    LocalPool(1).run(dict, range(6), jobs.__getitem__, results.__setitem__,
                     failures.__setitem__)
    assert failures == {5: DIED}
    assert results == {i: {"index": i} for i in range(5)}


def test_dask_local_cluster_gives_the_same_results(scenarios, tmp_path, capsys):
    from distributed import LocalCluster

    scenario = scenarios / "fsmc.toml"
    args = ["--vary", "arm.gear_stiffness=5e3:1e4:2", "--sample", MC[0], "--samples", "8",
            "--seed", "5"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        rc = main(["sweep", str(scenario), "--out", str(tmp_path / "dask"), *args,
                   "--scheduler", cluster.scheduler_address])
        assert rc == 0, capsys.readouterr().err
        assert "on dask workers" in capsys.readouterr().out
        # and the same on a cluster, resumed: nothing left to run
        plan = plan_sweep(scenario, ["arm.gear_stiffness=5e3:1e4:2"], MC, samples=8, seed=5)
        again = run_sweep(plan, tmp_path / "dask", scheduler=cluster.scheduler_address,
                          resume=True, stream=io.StringIO(), summary=False)
        assert again.ran == 0 and again.backend == "dask"
    run_sweep(plan, tmp_path / "local", workers=0, stream=io.StringIO(), summary=False)
    dask_rows = _rows(tmp_path / "dask" / "results.sqlite")
    assert sorted(dask_rows) == list(range(16))
    assert dask_rows == _rows(tmp_path / "local" / "results.sqlite")


# --- pieces --------------------------------------------------------------------------------

def test_store_refuses_a_second_row_for_a_point(tmp_path):
    with Store(tmp_path / "r.sqlite", "h") as st:
        st.add(0, {"a": 1.0}, "ok", None, {"x": float("nan"), "y": [1.0, float("inf")]}, 0.1)
        with pytest.raises(sqlite3.IntegrityError):
            st.add(0, {"a": 1.0}, "ok", None, {}, 0.1)
        with pytest.raises(ValueError):
            st.add(1, {}, "fine", None, {})
        (row,) = st.rows()
    assert row.metrics == {"x": None, "y": [1.0, None]}
    with Store(tmp_path / "r.sqlite", "h") as st:
        assert st.done() == {0} and st.count() == 1


def test_progress_bar_on_a_terminal_and_plain_lines_otherwise():
    # a terminal: tqdm's bar, redrawn in place, with the resumed runs counted in
    tty = io.StringIO()
    p = Progress(20, done=5, stream=tty, tty=True)
    for k in range(15):
        p.update("diverged" if k == 3 else "ok")
    p.close()
    text = tty.getvalue()
    assert text.startswith("\r") and text.endswith("\n") and text.count("\n") == 1
    last = text.rsplit("\r", 1)[-1]
    assert "sweep: 100%" in last and "20/20" in last and "run/s" in last
    assert "1 diverged" in last
    # a file or a pipe: a plain line at each tenth, never a carriage return
    plain = io.StringIO()
    p = Progress(1000, stream=plain, tty=False)
    for k in range(1000):
        p.update("diverged" if k % 100 == 0 else "ok")
    p.close()
    lines = plain.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in plain.getvalue()
    assert [ln.split()[1] for ln in lines] == [f"{100 * k}/1000" for k in range(1, 11)]
    assert lines[-1].startswith("sweep: 1000/1000 (100%)") and lines[-1].endswith("10 diverged")
    assert "run/s" in lines[-1] and "ETA" in lines[-1]
    # a resumed sweep with nothing left says so once, without a rate it cannot know
    plain = io.StringIO()
    Progress(10, done=10, stream=plain, tty=False).close()
    assert plain.getvalue() == "sweep: 10/10 (100%) ?run/s, ETA ?\n"


def test_progress_rate_counts_from_the_first_finished_run(monkeypatch):
    clock = iter([100.0, 160.0, 161.0, 162.0, 163.0])  # 60 s of worker start-up first
    import types

    import flexarm.sweep.progress as progress

    monkeypatch.setattr(progress, "time", types.SimpleNamespace(monotonic=lambda: next(clock)))
    plain = io.StringIO()
    p = Progress(100, stream=plain, tty=False, interval=1e9)
    assert p.rate is None
    p.update()
    assert p.rate is None  # one run gives no rate yet
    p.update()
    p.update()
    assert p.rate == pytest.approx(1.0)  # 2 runs in the 2 s after the first, not 3 in 63 s
