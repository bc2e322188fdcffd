"""The command line: outputs, one-line errors with exit code 2, the reproduce job."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from flexarm.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCEN = ROOT / "scenarios"


def run_cli(*args):
    p = subprocess.run([sys.executable, "-m", "flexarm.cli", *args], capture_output=True,
                       text=True, cwd=ROOT, timeout=600)
    return p.returncode, p.stdout, p.stderr


def test_modes_json(capsys):
    assert main(["modes", "--json", "--n-modes", "3"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["clamped"]["beta_L"][0] == pytest.approx(1.27960, abs=1e-5)
    free = data["chain_free"]["omega_rad_s"]
    assert len(free) == 4 and free == sorted(free) and free[0] > 0  # rigid mode left out
    assert len(data["chain_motor_locked"]["omega_rad_s"]) == 4
    assert data["clamped"]["freq_hz"][0] == pytest.approx(data["clamped"]["omega_rad_s"][0]
                                                          / (2 * 3.141592653589793))


def test_modes_table_and_plot(tmp_path, capsys):
    png = tmp_path / "modes.png"
    assert main(["modes", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "1.27960" in out and "motor locked" in out
    assert png.stat().st_size > 1000


@pytest.mark.parametrize("text,key", [
    ("[arm]\ntip_mass = -1\n", "arm.tip_mass"),
    ("[arm]\nlenght = 1.0\n", "arm.lenght"),
    ("[model]\nn_modes = 0\n", "model.n_modes"),
    ("[model]\nnonlinearity = 'exact'\n", "model.nonlinearity"),
    ("[arm]\nmodal_damping = [0.01, 0.02, 0.03]\n", "arm.modal_damping"),
    ("[simulation]\nduration = -1.0\n", "simulation.duration"),
    ("[controller]\ntype = 'smc'\nlambda = -3.0\n", "controller.lambda"),
    ("[disturbance]\nentry = 'wrist'\n", "disturbance.entry"),
    ("[controller]\ntype = 'openloop'\ntorque_file = 'missing.csv'\n", "controller.torque_file"),
    ("[arm]\ndensity = nan\n", "arm.density"),
    ("[simulation]\nintegrator = 'euler'\n", "simulation.integrator"),
    ("[simulation]\nplant = 'rigid'\nintegrator = 'etd4'\n", "simulation.integrator"),
])
def test_bad_config_one_line_error(tmp_path, text, key):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "out"
    rc, so, se = run_cli("simulate", str(f), "--out", str(out))
    assert rc == 2
    lines = se.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in se, se
    assert key in lines[0]
    assert not out.exists()  # nothing written on refusal


def test_integrator_defaults_per_model():
    """[simulation] integrator is resolved into settings.toml: "etd4" for the flexible
    "elastica" (the default) and "linear", "rk4" for the other options and the rigid plant;
    a given value is kept and built."""
    from flexarm import ETD4, RK4
    from flexarm.scenario import build, resolve

    def integ(**tables):
        return resolve(tables)["simulation"]["integrator"]

    assert integ() == "etd4"
    assert integ(model={"nonlinearity": "linear"}) == "etd4"
    for nl in ("stiffened", "stiffened_second_order", "paper"):
        assert integ(model={"nonlinearity": nl}) == "rk4"
    assert integ(simulation={"plant": "rigid"}) == "rk4"
    st = resolve({"simulation": {"integrator": "rk4", "omega_h": 0.25}})
    assert build(st).integrator == RK4(0.25)
    st = resolve({"model": {"nonlinearity": "stiffened"}, "simulation": {"integrator": "etd4"}})
    assert build(st).integrator == ETD4()


def test_bad_config_keeps_previous_output(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text('{"old": 1}')
    f = tmp_path / "bad.toml"
    f.write_text("[arm]\ngear_ratio = 0\n")
    rc, _, se = run_cli("simulate", str(f), "--out", str(out))
    assert rc == 2 and "arm.gear_ratio" in se
    assert json.loads((out / "metrics.json").read_text()) == {"old": 1}


def test_simulate_openloop_writes_outputs(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", str(SCEN / "openloop_bangbang.toml"), "--out", str(out)]) == 0
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:12] == ["t", "theta_M", "theta_J", "dtheta_M", "dtheta_J", "q_1", "q_2",
                           "u_tip", "root_strain", "tau_M", "dq_1", "dq_2"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok" and metrics["max_abs_torque_Nm"] == pytest.approx(0.05)
    settings = (out / "settings.toml").read_text()
    assert 'nonlinearity = "paper"' in settings and "gear_stiffness = 7500.0" in settings
    assert (out / "plot.png").stat().st_size > 1000
    import tomllib

    st = tomllib.loads(settings)  # the resolved settings are valid TOML again
    assert st["simulation"]["record_rate"] == 1000.0
    lines = (out / "timeseries.csv").read_text().splitlines()
    assert len(lines) == 1 + 2001  # 2 s at 1 kHz, both ends


def test_divergence_reports_time_and_state(tmp_path):
    out = tmp_path / "run"
    rc = main(["simulate", str(SCEN / "paper_flexible_composite.toml"), "--out", str(out)])
    assert rc == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and "diverged at t =" in m["message"]
    assert m["max_abs_error_deg"] is None


@pytest.mark.long
def test_reproduce_quick_keys(quick_reproduce):
    out, m = quick_reproduce       # tests/conftest.py: main(["reproduce", ..., "--quick"])
    for key in ("rigid.smc.max_abs_error_deg", "rigid.smc.torque_tv_per_s",
                "rigid.fsmc.max_abs_error_deg", "rigid.fsmc.torque_tv_per_s",
                "flexible_paper_design.status", "lqr.paper_gain", "lqr.computed_gain_corrected",
                "rest_to_rest.composite.residual_tip_mm", "rest_to_rest.slow_only.residual_tip_mm"):
        node = m
        for part in key.split("."):
            assert part in node, key
            node = node[part]
    report = (out / "report.md").read_text()
    assert report.count("![") >= 5
    from PIL import Image

    for key in ("sine", "rest_to_rest"):  # the report shows the two animations
        assert f"](animation_{key}.gif)" in report
        with Image.open(out / f"animation_{key}.gif") as im:
            assert im.format == "GIF" and im.n_frames == m["animations"][key]["frames"] > 1


# --- first-run rough edges (issue 11) -------------------------------------------------------

def test_modes_config_with_only_arm(tmp_path, capsys):
    f = tmp_path / "arm.toml"
    f.write_text("[arm]\ntip_mass = 0.0\n")
    assert main(["modes", "--config", str(f)]) == 0
    out = capsys.readouterr().out
    assert "m_p = 0 kg" in out and "1.87510" in out  # no payload: the clamped-free beam
    assert main(["modes", "--config", str(f), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["clamped"]["beta_L"][0] == pytest.approx(1.875104, abs=1e-6)
    f.write_text("[model]\nn_modes = 3\n")
    assert main(["modes", "--config", str(f), "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)["clamped"]["beta_L"]) == 3


def test_modes_config_still_checks_arm_and_model(tmp_path, capsys):
    f = tmp_path / "arm.toml"
    f.write_text("[arm]\ntip_mass = -1.0\n")
    assert main(["modes", "--config", str(f)]) == 2
    assert "arm.tip_mass" in capsys.readouterr().err
    f.write_text("[arms]\ntip_mass = 0.1\n")
    assert main(["modes", "--config", str(f)]) == 2
    assert "arms is not a known scenario table" in capsys.readouterr().err


def test_scenario_without_controller_runs_with_zero_torque(tmp_path, capsys):
    f = tmp_path / "free.toml"
    f.write_text("[simulation]\nduration = 0.5\nq0 = [0.01, 0.0]\n")
    out = tmp_path / "run"
    assert main(["simulate", str(f), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "no [controller]" in text and "torque is zero" in text and "composite" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and m["max_abs_torque_Nm"] == 0.0
    assert m["max_abs_tip_mm"] > 1.0  # the released beam vibrates
    import tomllib

    st = tomllib.loads((out / "settings.toml").read_text())
    assert st["controller"]["type"] == "none"
    # the resolved settings run again as a scenario
    again = tmp_path / "again.toml"
    again.write_text((out / "settings.toml").read_text())
    assert main(["simulate", str(again), "--out", str(tmp_path / "run2")]) == 0


def test_controller_table_without_type_lists_the_types(tmp_path, capsys):
    f = tmp_path / "half.toml"
    f.write_text("[controller]\nsample_time = 0.002\n")
    assert main(["simulate", str(f), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.type" in err[0] and "torque_file" not in err[0]
    for t in ("none", "openloop", "smc", "fsmc", "pd", "computed_torque", "composite"):
        assert t in err[0]
    assert not (tmp_path / "run").exists()
