"""flexarm animate: the drawn arm is the model's, the GIF is valid, bad options are refused."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flexarm.arm import NONLINEARITIES, ArmModel, ArmParameters
from flexarm.arm.quadrature import slope_integral
from flexarm.cli import main
from flexarm.io.animation import SIZE_PX, ArmAnimation, frame_count
from flexarm.io.run import read_run
from flexarm.scenario import resolve_model

SCEN = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("anim") / "run"
    assert main(["simulate", str(SCEN / "retuned_flexible_composite.toml"), "--out",
                 str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def run(run_dir):
    columns, raw = read_run(run_dir)
    st = resolve_model(raw)
    model = ArmModel(ArmParameters(**st["arm"]), st["model"]["n_modes"],
                     st["model"]["nonlinearity"])
    return model, columns


def test_animate_writes_a_gif_of_duration_times_fps_frames(run_dir, capsys):
    assert main(["animate", str(run_dir), "--fps", "10"]) == 0
    assert "50 frames" in capsys.readouterr().out
    with Image.open(run_dir / "animation.gif") as im:
        assert im.format == "GIF" and im.size == SIZE_PX
        assert im.n_frames == 5 * 10  # the scenario's 5 s at 10 fps
        total = 0
        for k in range(im.n_frames):
            im.seek(k)
            total += im.info["duration"]
        assert total == 5000  # plays in real time


def test_drawn_tip_is_the_model_tip_at_the_frame_time(run):
    model, columns = run
    anim = ArmAnimation(model, columns, fps=25.0)
    assert anim.n_frames == 125
    t, L = columns["t"], model.params.length
    names = model.layout.names()
    for i in (0, 1, 37, 60, 124):
        j = int(np.argmin(np.abs(t - anim.times[i])))
        assert t[j] == pytest.approx(i / 25.0, abs=1e-12)  # a recorded instant
        x = np.array([columns[k][j] for k in names])
        art = anim.draw(i)
        tip = np.concatenate(art["tip"].get_data())
        np.testing.assert_allclose(tip, model.tip_position(x), rtol=0, atol=1e-12)
        bx, by = art["beam"].get_data()
        assert (bx[-1], by[-1]) == (tip[0], tip[1])  # the beam ends at the tip itself
        np.testing.assert_allclose((bx[0], by[0]), (0.0, 0.0), atol=1e-12)  # at the hub
        # its distance from the hub: the link's own hub-frame tip (for the scenario's
        # "elastica", the integrals of cos and sin of the tangent angle)
        np.testing.assert_allclose(np.hypot(tip[0], tip[1]),
                                   np.hypot(model.tip_axial(x), model.tip_deflection(x)),
                                   rtol=1e-12)
        assert model.tip_axial(x) <= L
        if i == 60:
            assert model.tip_axial(x) < L - 0.005  # drawn in: by 8.6 mm at 10 cm of deflection
            # the paper's task bends this arm: the drawing is no straight line
            assert np.max(np.abs(by * np.cos(x[1]) - bx * np.sin(x[1]))) > 0.05
    # the insets show the record up to the frame, not beyond
    art = anim.draw(60)
    assert art["tau"].get_data()[0][-1] == pytest.approx(2.4)
    assert art["err_dot"].get_data()[1][0] == pytest.approx(np.degrees(
        columns["error"][np.argmin(np.abs(t - 2.4))]))
    anim.close()


def test_a_payload_change_is_shown(run):
    """A run's [[events]]: before the change the tip's marker and no note; after it the
    marker's area in proportion to the payload, and the note says what was caught."""
    model, columns = run
    m0 = model.params.tip_mass
    anim = ArmAnimation(model, columns, fps=10.0, events=[{"time": 2.0, "tip_mass": 2 * m0}])
    try:
        before = anim.draw(int(np.searchsorted(anim.times, 1.0)))
        assert before["payload"].get_text() == ""
        assert before["tip"].get_markersize() == pytest.approx(8.0)
        after = anim.draw(int(np.searchsorted(anim.times, 3.0)))
        assert after["payload"].get_text().startswith(f"caught {m0:g} kg at 2 s")
        assert after["tip"].get_markersize() == pytest.approx(8.0 * np.sqrt(2.0))
    finally:
        anim.close()


def test_frame_between_records_is_interpolated(run):
    model, columns = run
    anim = ArmAnimation(model, columns, fps=30.0, speed=0.7)
    assert anim.n_frames == frame_count(columns["t"], 30.0, 0.7) == int(5 * 30 / 0.7)
    i = 7
    ti = i * 0.7 / 30.0
    names = model.layout.names()
    x = np.array([np.interp(ti, columns["t"], columns[k]) for k in names])
    tip = np.concatenate(anim.draw(i)["tip"].get_data())
    np.testing.assert_allclose(tip, model.tip_position(x), atol=1e-12)
    anim.close()


def test_exaggerate_scales_the_modal_amplitudes(run):
    model, columns = run
    plain = ArmAnimation(model, columns, fps=5.0)
    big = ArmAnimation(model, columns, fps=5.0, exaggerate=3.0)
    rigid = ArmAnimation(model, columns, fps=5.0, exaggerate=0.0)
    i = 12
    x = plain.states_at(plain.times[i])
    x3 = x.copy()
    x3[model.layout.q] *= 3.0
    np.testing.assert_allclose(big.tip[i], model.tip_position(x3), atol=1e-12)
    # with no deflection drawn, the beam is the straight rigid line at theta_J
    L, th = model.params.length, x[1]
    np.testing.assert_allclose(rigid.tip[i], (L * np.cos(th), L * np.sin(th)), atol=1e-12)
    assert np.linalg.norm(big.tip[i] - rigid.tip[i]) > 2 * np.linalg.norm(
        plain.tip[i] - rigid.tip[i])
    for a in (plain, big, rigid):
        a.close()


def _bent_states_and_beam(model):
    """Two bent states of a 3-mode model (hub at 0.4 and -2 rad, 3 cm modal amplitudes),
    9 stations along the beam and the beam's drawn points there, (2, 9, 2); its last
    station is the model's tip position, to rounding."""
    rng = np.random.default_rng(3)
    x = np.stack([model.rest_state(th) for th in (0.4, -2.0)])
    x[:, model.layout.q] = rng.normal(scale=0.03, size=(2, 3))
    xs = np.linspace(0.0, model.params.length, 9)
    pts = model.beam_position(x, xs)
    assert pts.shape == (2, 9, 2)
    np.testing.assert_allclose(pts[:, -1], model.tip_position(x), rtol=0, atol=1e-14)
    return x, xs, pts


@pytest.mark.parametrize("nl", [nl for nl in NONLINEARITIES if nl != "elastica"])
def test_beam_position_is_deflection_plus_foreshortening(nl):
    model = ArmModel(n_modes=3, nonlinearity=nl)
    x, xs, pts = _bent_states_and_beam(model)
    for k in range(2):
        th, q = x[k, 1], x[k, model.layout.q]
        # back in the hub frame: axial x + s(x), transverse u(x) = model.deflection
        c, s = np.cos(th), np.sin(th)
        axial = pts[k, :, 0] * c + pts[k, :, 1] * s
        trans = -pts[k, :, 0] * s + pts[k, :, 1] * c
        np.testing.assert_allclose(trans, model.deflection(x[k], xs), atol=1e-14)
        short = (-0.5 * np.einsum("i,pij,j->p", q, slope_integral(model.modes, xs), q)
                 if nl in ("stiffened", "stiffened_second_order") else 0.0)
        np.testing.assert_allclose(axial, xs + short, atol=1e-14)
    # deflection of an array of states is the deflection of each
    np.testing.assert_allclose(model.deflection(x, xs)[1], model.deflection(x[1], xs))


def test_elastica_beam_position_integrates_the_tangent():
    """"elastica": the beam at arc length s is int_0^s (cos alpha, sin alpha) in the hub
    frame.  Against a 20,001-point trapezoidal rule of the same integral (error ~2e-10 m
    at 3 cm modal amplitudes) to 1e-9 m; its last station is tip_position (to rounding),
    and deflection() is its transverse part."""
    model = ArmModel(n_modes=3, nonlinearity="elastica")
    x, xs, pts = _bent_states_and_beam(model)
    L = model.params.length
    s = np.linspace(0.0, L, 20001)
    for k in range(2):
        th, q = x[k, 1], x[k, model.layout.q]
        alpha = th + q @ model.modes.shape(s, 1)
        for comp, f in ((0, np.cos(alpha)), (1, np.sin(alpha))):
            cum = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(s))])
            np.testing.assert_allclose(pts[k, :, comp], np.interp(xs, s, cum), atol=1e-9)
        c, sn = np.cos(th), np.sin(th)
        trans = -pts[k, :, 0] * sn + pts[k, :, 1] * c
        np.testing.assert_allclose(trans, model.deflection(x[k], xs), atol=1e-14)


def test_gif_delays_keep_real_time_at_any_fps(run):
    model, columns = run
    anim = ArmAnimation(model, columns, fps=15.0)
    d = anim.gif_durations_ms()
    assert len(d) == anim.n_frames == 75
    assert set(d) == {60, 70} and sum(d[:15]) == 1000 and sum(d) == 5000
    anim.close()


def test_mp4_where_ffmpeg_is_available(run_dir, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "arm.mp4"
    assert main(["animate", str(run_dir), "--out", str(out), "--fps", "5"]) == 0
    head = out.read_bytes()[:12]
    assert head[4:8] == b"ftyp"  # an MP4 (ISO base media) file
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("args,key", [
    (["--fps", "0"], "--fps"),
    (["--fps", "60"], "--fps"),
    (["--fps", "nan"], "--fps"),
    (["--speed", "0"], "--speed"),
    (["--speed", "1000"], "--speed"),
    (["--exaggerate", "-1"], "--exaggerate"),
    (["--out", "arm.avi"], "--out"),
    (["--fps", "50", "--speed", "0.01"], "frames"),
])
def test_bad_options_one_line_error(run_dir, tmp_path, capsys, args, key):
    args = [a if a != "arm.avi" else str(tmp_path / "arm.avi") for a in args]
    out = tmp_path / "a.gif"
    if "--out" not in args:
        args += ["--out", str(out)]
    assert main(["animate", str(run_dir), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0], err
    assert "allowed" in err[0] or "at most" in err[0] or ".gif or .mp4" in err[0], err
    assert not list(tmp_path.iterdir())  # nothing written


def test_run_dir_without_files_one_line_error(tmp_path, capsys):
    assert main(["animate", str(tmp_path / "missing")]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "settings.toml").write_text("[arm]\n")
    assert main(["animate", str(tmp_path / "half")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "timeseries.csv" in err[0] and "flexarm simulate" in err[0]
    (tmp_path / "half" / "timeseries.csv").write_text("t,theta_M\n0,0\n")
    assert main(["animate", str(tmp_path / "half")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "theta_J" in err[0]
    assert sorted(p.name for p in (tmp_path / "half").iterdir()) == ["settings.toml",
                                                                    "timeseries.csv"]


def test_a_failed_animation_keeps_the_previous_file(run_dir, tmp_path, capsys):
    out = tmp_path / "a.gif"
    out.write_bytes(b"old")
    assert main(["animate", str(run_dir), "--out", str(out), "--speed", "0.01",
                 "--fps", "50"]) == 2
    assert out.read_bytes() == b"old"


def test_an_interrupted_mp4_leaves_no_file_and_no_ffmpeg(run, tmp_path, monkeypatch):
    pytest.importorskip("imageio_ffmpeg")
    import psutil

    model, columns = run
    anim = ArmAnimation(model, columns, fps=5.0)
    real = anim.render

    def render(i):
        if i == 10:
            raise KeyboardInterrupt
        return real(i)

    monkeypatch.setattr(anim, "render", render)
    before = {p.pid for p in psutil.Process().children()}
    with pytest.raises(KeyboardInterrupt):
        anim.save(tmp_path / "arm.mp4")
    assert not list(tmp_path.iterdir())
    left = [p for p in psutil.Process().children() if p.pid not in before]
    assert not [p for p in left if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    anim.close()
