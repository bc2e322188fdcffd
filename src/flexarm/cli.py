"""The ``flexarm`` command line: modes, simulate, animate, sweep, reproduce.

Bad input is reported as one line ``flexarm: error: ...`` on stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from .errors import FlexarmError

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other error
        self.exit(2, f"{self.prog}: error: {message}\n")


def _arm_from(args):
    from .arm import NONLINEARITIES, ArmParameters
    from .io.tomlfile import load_toml
    from .scenario import resolve_model

    if args.config:
        st = resolve_model(load_toml(args.config))
        n = st["model"]["n_modes"]
        nl = st["model"]["nonlinearity"]
        params = ArmParameters(**st["arm"])
    else:
        n, nl, params = 2, NONLINEARITIES[0], ArmParameters()
    if args.n_modes is not None:
        n = args.n_modes
    if getattr(args, "nonlinearity", None):
        nl = args.nonlinearity
    return params, n, nl


def cmd_modes(args) -> int:
    from .arm import ArmModel
    from .arm.linear import channel_zeros
    from .arm.modes import _check_n

    params, n, nl = _arm_from(args)
    _check_n(n)
    model = ArmModel(params, n, nl)
    modes = model.modes
    free = model.chain_frequencies()
    locked = model.chain_frequencies(motor_locked=True)
    data = {"clamped": {"beta_L": modes.beta_L.tolist(), "omega_rad_s": modes.omega.tolist(),
                        "freq_hz": modes.freq_hz.tolist()},
            "chain_free": {"omega_rad_s": free.tolist()},
            "chain_motor_locked": {"omega_rad_s": locked.tolist()}}
    if args.plot:
        from .io.plotting import plot_modes

        plot_modes(modes, args.plot)
    speeds = _hub_speeds(args)
    if speeds:
        data["hub_speed"] = _campbell_data(params, n, speeds)
    if args.campbell:
        from .io.plotting import plot_campbell

        plot_campbell(_campbell_data(params, n, np.linspace(0.0, max(speeds or [30.0]), 61)),
                      args.campbell)
    zeros = channel_zeros(model)
    data["zeros_rad_s"] = {k: [[float(z.real), float(z.imag)] for z in v]
                           for k, v in zeros.items()}
    if args.bode:
        _bode(model, free, zeros, args.bode)
    if args.json:
        json.dump(data, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    p = params
    print(f"Clamped-mass modes: L = {p.length:g} m, rho*A = {p.rho_a:.4g} kg/m, "
          f"EI = {p.bending_stiffness:g} N m^2, m_p = {p.tip_mass:g} kg "
          f"(mass ratio {p.mass_ratio:.4f})")
    print(f"{'mode':>4} {'beta L':>10} {'omega [rad/s]':>14} {'f [Hz]':>10}")
    for i in range(n):
        print(f"{i + 1:>4} {modes.beta_L[i]:>10.5f} {modes.omega[i]:>14.3f} "
              f"{modes.freq_hz[i]:>10.3f}")
    print()
    print(f"Chain (motor + gear K = {p.gear_stiffness:g} N m/rad, N = {p.gear_ratio:g} "
          "+ hub + beam + payload), rad/s:")
    print(f"{'':>4} {'free':>14} {'motor locked':>14}")
    for i in range(max(len(free), len(locked))):
        a = f"{free[i]:>14.3f}" if i < len(free) else " " * 14
        b = f"{locked[i]:>14.3f}" if i < len(locked) else " " * 14
        print(f"{i + 1:>4} {a} {b}")
    if speeds:
        print("\nFree-chain flexible frequencies at steady hub speed (rad/s):")
        for nl_name, rows in data["hub_speed"]["models"].items():
            for w, freqs in zip(speeds, rows, strict=True):
                txt = ", ".join(f"{f:.3f}" for f in freqs[:3])
                print(f"  {nl_name:>22} at {w:g} rad/s: {txt}")
    print("\nZeros of tau_M -> output, rad/s (finite ones; +-j w on the imaginary axis):")
    for name, z in zeros.items():
        print(f"  {name:>16}: {_zeros_text(z)}")
    if args.plot:
        print(f"\nmode shapes written to {args.plot}")
    if args.campbell:
        print(f"Campbell diagram written to {args.campbell}")
    if args.bode:
        print(f"frequency responses written to {args.bode}")
    return 0


def _zeros_text(z) -> str:
    origin = int(np.sum(z == 0))
    parts = [f"0 (x{origin})"] if origin else []
    for v in z:
        if v == 0 or v.imag < 0:
            continue  # one of each conjugate pair
        if abs(v.real) <= 1e-6 * abs(v):
            parts.append(f"+-{abs(v.imag):.4g}j")
        elif abs(v.imag) <= 1e-6 * abs(v):
            parts.append(f"{v.real:.4g}" + (" (NMP)" if v.real > 0 else ""))
        else:
            parts.append(f"{v.real:.4g}+-{v.imag:.4g}j" + (" (NMP)" if v.real > 0 else ""))
    return ", ".join(parts) or "none"


def _bode(model, poles, zeros, path) -> None:
    """Frequency responses tau_M -> theta_M, theta_J, u_tip, root strain, tip acceleration."""
    from .io.plotting import plot_bode

    sys_ = model.statespace()
    w = np.logspace(0, np.log10(3 * poles.max()), 3000)
    # the undamped arm's G(jw) is real, its phase only 0 or 180 deg: evaluated a little
    # right of the axis, s = (j + eta) w, every pole and zero on the axis is seen as if
    # damped by eta, so the peaks are finite and the phase steps by -180 deg at each pole
    # and +180 at each zero (none for the tip accelerometer's mirrored real pair)
    eta = 5e-3
    g = sys_((1j + eta) * w)          # (outputs, inputs, frequencies)
    responses = {name: g[i, 0] for i, name in enumerate(sys_.output_labels)}
    plot_bode(w, responses, poles, zeros, path,
              f"tau_M -> outputs, n = {model.n_modes}, {model.nonlinearity}, linearised at "
              f"rest (s = (j + {eta:g}) w)")


def _hub_speeds(args):
    if not args.hub_speed:
        return []
    out = []
    for part in args.hub_speed.split(","):
        try:
            v = float(part)
        except ValueError:
            raise FlexarmError(f"--hub-speed = {args.hub_speed!r}: give comma-separated "
                               "numbers in rad/s, e.g. 0,10,20") from None
        if not np.isfinite(v) or abs(v) > 1e4:
            raise FlexarmError(f"--hub-speed value {part!r} is out of range: allowed "
                               "-1e4 to 1e4 rad/s")
        out.append(v)
    return out


def _campbell_data(params, n, speeds):
    """First chain frequencies against steady hub speed for every nonlinearity option."""
    from .arm import NONLINEARITIES, ArmModel

    models = {}
    for nl in NONLINEARITIES:
        m = ArmModel(params, n, nl)
        models[nl] = [m.chain_frequencies(hub_speed=float(w)).tolist() for w in speeds]
    return {"speeds_rad_s": [float(w) for w in speeds], "models": models}


def cmd_simulate(args) -> int:
    from .io.run import write_run
    from .io.tomlfile import load_toml
    from .scenario import CONTROLLER_TYPES, build, resolve

    path = Path(args.scenario)
    settings = resolve(load_toml(path), path.parent)
    if settings["controller"]["type"] == "rig" and sys.stderr.isatty():
        # the one design that takes seconds: say so before it starts, not after
        print("flexarm: designing the rig controller (a move's closed-loop plan takes up "
              "to a minute the first time, then comes from the design cache)",
              file=sys.stderr, flush=True)
    sc = build(settings)
    info = getattr(sc.controller, "info", None) or {}
    if info.get("plan") == "closed_loop":
        # the one design step that takes seconds: say what it cost, or that it did not
        how = ("read from the design cache" if info.get("plan_cache") == "hit" else
               f"designed in {info['plan_closed_loop_seconds']:.1f} s "
               f"({info['plan_closed_loop_runs']} runs; kept in the design cache)")
        print(f"the move's path, planned on the closed loop: {how}; worst design-run tip "
              f"residual {max(info['plan_closed_loop_residual_tip_m']):.2g} m, open-loop "
              f"plan {max(info['plan_open_loop_residual_tip_m']):.2g} m")
    res = sc.run(progress=None)
    metrics = sc.metrics(res)
    metrics["plant"] = res.plant
    metrics["nonlinearity"] = sc.model.nonlinearity
    title = settings.get("title") or path.stem
    ctype = settings["controller"]["type"]
    write_run(args.out, res, metrics, settings, f"{title} ({ctype})")
    if ctype == "none":
        print("no [controller] in the scenario: the motor torque is zero (controller.type = "
              "none; the others are " + ", ".join(t for t in CONTROLLER_TYPES if t != "none")
              + ")")
    print(res.message)
    if not res.success:
        print(f"flexarm: warning: {res.message}", file=sys.stderr)
    for k in ("max_abs_error_deg", "max_abs_torque_Nm", "max_abs_tip_mm"):
        if metrics.get(k) is not None:
            print(f"  {k} = {metrics[k]:.6g}")
    st = metrics.get("controller_status")
    if st:
        print(f"  controller_status = {st['state']}" + (
            f" at t = {st['time']:.4g} s ({st['reason']}; {st['rejected_samples']} samples "
            "rejected)" if st["state"] != "ok" else ""))
    print(f"results written to {args.out}")
    return 0 if res.success else 1


def cmd_animate(args) -> int:
    import time

    from .arm import ArmModel, ArmParameters
    from .io.animation import animate, check_options
    from .io.run import read_run
    from .scenario import resolve_model

    run_dir = Path(args.run_dir)
    out = Path(args.out) if args.out else run_dir / "animation.gif"
    check_options(out, args.fps, args.speed, args.exaggerate)  # before reading anything
    columns, raw = read_run(run_dir)
    st = resolve_model(raw)
    model = ArmModel(ArmParameters(**st["arm"]), st["model"]["n_modes"],
                     st["model"]["nonlinearity"])
    ctype = raw.get("controller", {}).get("type") if isinstance(raw.get("controller"),
                                                                dict) else None
    title = (raw.get("title") or run_dir.resolve().name) + (f" ({ctype})" if ctype else "")
    t0 = time.perf_counter()
    events = raw.get("events", [])
    events = [e for e in events if isinstance(e, dict) and "time" in e and "tip_mass" in e] \
        if isinstance(events, list) else []
    info = animate(model, columns, out, args.fps, args.speed, args.exaggerate, title,
                   events)
    print(f"{info.frames} frames ({info.duration_s:g} s of simulation at {info.fps:g} fps, "
          f"speed {info.speed:g}x) rendered in {time.perf_counter() - t0:.1f} s")
    print(f"animation written to {out}")
    return 0


def cmd_sweep(args) -> int:
    from .sweep import plan_sweep, run_sweep

    plan = plan_sweep(args.scenario, args.vary, args.sample, args.samples, args.seed,
                      redesign=args.redesign)
    out = run_sweep(plan, Path(args.out), args.workers, args.scheduler, args.resume)
    counts = ", ".join(f"{out.counts.get(s, 0)} {s}" for s in ("ok", "diverged", "error"))
    print(f"{out.n_points} points ({counts}); {out.ran} run now on {out.backend} workers "
          f"in {out.elapsed_s:.1f} s")
    print(f"results written to {args.out} (summary.md, results.sqlite, results.csv)")
    return 0


def cmd_reproduce(args) -> int:
    from .reproduce import reproduce

    reproduce(Path(args.out), quick=args.quick)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from ._version import __version__

    p = _Parser(prog="flexarm", description="Flexible-joint / flexible-link manipulator "
                "modelling, control and simulation.")
    p.add_argument("--version", action="version", version=f"flexarm {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    m = sub.add_parser("modes", help="assumed-mode and chain frequencies")
    m.add_argument("--config", help="scenario TOML whose [arm] and [model] to use")
    m.add_argument("--n-modes", type=int, help="number of modes (default 2 or the config's)")
    m.add_argument("--json", action="store_true", help="print JSON to stdout")
    m.add_argument("--plot", help="write the mode shapes (paper Fig. 6) to this PNG")
    m.add_argument("--nonlinearity",
                   help="plant model (default: the config's, else elastica)")
    m.add_argument("--hub-speed", help="comma-separated steady hub speeds (rad/s) at which to "
                   "list the chain frequencies of every model option")
    m.add_argument("--campbell", help="write a Campbell diagram (frequencies vs hub speed, "
                   "each model option) to this PNG")
    m.add_argument("--bode", help="write the frequency responses from the motor torque to "
                   "each sensor's output, poles and zeros marked, to this PNG")
    m.set_defaults(func=cmd_modes)
    s = sub.add_parser("simulate", help="run a scenario TOML")
    s.add_argument("scenario")
    s.add_argument("--out", required=True, help="output folder")
    s.set_defaults(func=cmd_simulate)
    a = sub.add_parser("animate", help="draw a simulated run (GIF, or MP4 with ffmpeg)")
    a.add_argument("run_dir", metavar="RUN_DIR",
                   help="folder written by flexarm simulate (timeseries.csv, settings.toml)")
    a.add_argument("--out", help="output file, .gif or .mp4 (default RUN_DIR/animation.gif)")
    a.add_argument("--fps", type=float, default=25.0,
                   help="frames per second, 1 to 50 (default 25)")
    a.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per second of playback, 0.01 to 100 (default 1)")
    a.add_argument("--exaggerate", type=float, default=1.0,
                   help="factor on the drawn deflection, 0 to 100 (default 1: as simulated)")
    a.set_defaults(func=cmd_animate)
    w = sub.add_parser("sweep", help="run a scenario over a grid or Monte Carlo sample of "
                       "settings (robustness)")
    w.add_argument("scenario")
    w.add_argument("--out", required=True, help="output folder (results.sqlite, summary.md)")
    w.add_argument("--vary", action="append", default=[], metavar="KEY=LO:HI:N",
                   help="grid over a dotted scenario key, e.g. arm.tip_mass=0.1:0.3:5")
    w.add_argument("--sample", action="append", default=[], metavar="KEY=DIST",
                   help="Monte Carlo: KEY=uniform(LO,HI) or KEY=normal(MU,SIGMA)")
    w.add_argument("--samples", type=int, help="Monte Carlo draws (default 100)")
    w.add_argument("--seed", type=int, help="random seed of the draws (default 0)")
    w.add_argument("--workers", type=int, help="local worker processes (default: one per "
                   "CPU; 0 runs in this process)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster of this scheduler (tcp://host:8786)")
    w.add_argument("--redesign", action="store_true",
                   help="design the controller afresh at every point, on that point's arm "
                   "and task (default: the controller keeps the nominal model and only the "
                   "plant takes the varied arm.* values)")
    w.add_argument("--resume", action="store_true",
                   help="continue the sweep in --out, running only the missing points")
    w.set_defaults(func=cmd_sweep)
    r = sub.add_parser("reproduce", help="reproduce the paper's section V into a folder")
    r.add_argument("--out", default="results")
    r.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")
    r.set_defaults(func=cmd_reproduce)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlexarmError as exc:
        print(f"flexarm: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"flexarm: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "),
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flexarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
