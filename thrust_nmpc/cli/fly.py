"""``thrust-nmpc fly SCENARIO``: fly a scenario's controller on a Crazyflie from this computer
(Section VII's set-up), or on the simulated Crazyflie.

    thrust-nmpc fly experiment-u-nmpc --uri radio://0/80/2M/E7E7E7E7E7 --dry-run   # connect, check, log; motors off
    thrust-nmpc fly experiment-u-nmpc --uri radio://0/80/2M/E7E7E7E7E7             # take off, NMPC, land
    thrust-nmpc fly experiment-nmpc-t --sim rotorpy --out out/sil                  # the same on simulated hardware
    thrust-nmpc fly experiment-u-nmpc --sim rotorpy --latency 0.01 --jitter 0.005 --loss 0.02
    thrust-nmpc fly experiment-u-nmpc --sim rotorpy --sim-fault stale-log@6         # a fault, for the checklist

The flight (``thrust_nmpc/station/flight.py``; docs/hardware.md has the checklist and every
convention with its source): connect, log the state estimate at 100 Hz, reset the estimator and wait
for it, pre-flight checks (link, battery, estimator converged, inside the geofence, firmware
settings); arm (zero set-points), take off with the high-level commander to the start point
``--reference`` + x0 of the file, hand over to the NMPC inside a ball around it, run the file's steps
on the wall clock (the set-point computed from x_k is sent at t_{k+1}; a missed deadline sends the
``shift`` action), hand back and land.  The supervisor lands on a geofence, tilt, speed or battery
breach, and stops the set-points and lands on a stale measurement (older than ``--stale-periods``
periods) or a lost link; Ctrl-C lands (twice: motors off).

``--uri`` needs cflib (``pip install 'thrust_nmpc[crazyflie]'``).  ``--sim rotorpy`` flies rotorpy's
Crazyflie in a thread on the wall clock behind the same link, with the file's measurement noise and
seed, ``--latency``, ``--jitter`` and ``--loss``; ``--clock-scale K`` runs it K times faster than real
time (for tests: the timing is then not the real one); ``--sim-link cflib`` puts cflib's whole stack
(the radio's code path) between the station and the simulated vehicle, over the emulated firmware; ``--sim-fault KIND@SECONDS[=VALUE]`` injects
``stale-log``, ``link-lost``, ``low-battery`` (=volts), ``push`` (=m/s²: a gust out of the geofence),
``tilt`` (=rad/s kick) or ``solve-overrun`` (the solve at that time made 1.2 Δt late), SECONDS after
the take-off command.

Writes in ``--out`` (default ``out/fly``): ``SCENARIO.csv`` (one row per period of the NMPC, the
columns of ``thrust-nmpc run``'s CSVs, so ``identify`` and the figures read it, plus ``thrust_cmd``,
``vbat``, ``meas_age_s``, ``wake_late_s``, ``send_late_s``, ``deadline_miss``), ``SCENARIO-samples.csv``
(every sample of the whole flight: the hover log for ``identify --thrust``) and ``SCENARIO-flight.json``
(events, outcome, timing statistics), also when the flight ends early.
Exit codes: 0 the flight completed (or the dry run's checks passed), 1 the supervisor ended it (landed)
or refused to take off, 2 bad input (file, options, URI, cflib missing, the link cannot be opened),
130 Ctrl-C (landed).
"""

from __future__ import annotations

import argparse
import json
import re
import sys

from .. import checks
from ..errors import ParameterError
from .common import OutputDir, report_stale, setup_logging, solver_options

URI_SCHEMES = ("radio", "usb", "udp", "tcp", "serial", "prrt")
CFLIB_HINT = "pip install 'thrust_nmpc[crazyflie]' (or: pip install cflib)"


def add_parser(sub) -> None:
    p = sub.add_parser("fly", help="fly a scenario's controller on a Crazyflie (or the simulated one)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="scenario file or packaged name (e.g. experiment-u-nmpc)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--uri", help="the Crazyflie's URI, e.g. radio://0/80/2M/E7E7E7E7E7 (needs cflib)")
    where.add_argument("--sim", choices=["rotorpy"], help="fly the simulated Crazyflie instead")
    p.add_argument("--dry-run", action="store_true", help="connect, check, log for --dry-run-s; motors stay off")
    p.add_argument("--dry-run-s", type=checks.cli_type(checks.number, "--dry-run-s", low=0.0, low_open=True),
                   default=2.0, help="how long a dry run logs [s] (default 2)")
    p.add_argument("--out", default="out/fly", help="output folder (default out/fly)")
    p.add_argument("--steps", type=checks.cli_type(checks.integer, "--steps", low=1), default=None,
                   help="NMPC periods to fly (default: the file's)")
    p.add_argument("--solver", default=None, help="override the file's solver (e.g. casadi_sqp)")
    p.add_argument("--mode", choices=["rebuild", "persistent"], default=None, help="override the file's mode")
    p.add_argument("--solver-option", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--reference", nargs=3, type=checks.cli_type(checks.number, "--reference"), default=[0.0, 0.0, 1.0],
                   metavar=("X", "Y", "Z"), help="the NMPC's origin in the lab frame [m] (default 0 0 1)")
    p.add_argument("--fence", nargs=6, type=checks.cli_type(checks.number, "--fence"),
                   default=[-1.0, -1.0, -0.1, 1.0, 1.0, 2.0], metavar=("XMIN", "YMIN", "ZMIN", "XMAX", "YMAX", "ZMAX"),
                   help="geofence box in the lab frame [m] (default -1 -1 -0.1 1 1 2)")
    p.add_argument("--tilt-max", type=checks.cli_type(checks.number, "--tilt-max", low=0.0, low_open=True, high=90.0),
                   default=30.0, help="tilt limit [deg] (default 30)")
    p.add_argument("--speed-max", type=checks.cli_type(checks.number, "--speed-max", low=0.0, low_open=True),
                   default=1.5, help="speed limit [m/s] (default 1.5)")
    p.add_argument("--stale-periods", type=checks.cli_type(checks.number, "--stale-periods", low=1.0), default=3.0,
                   help="a measurement older than this many periods is stale (default 3)")
    p.add_argument("--send-at", choices=["next", "asap"], default="next",
                   help="send the set-point at t_k+1 (the one-step delay the designs model; default) or once ready")
    p.add_argument("--takeoff-s", type=checks.cli_type(checks.number, "--takeoff-s", low=0.0, low_open=True),
                   default=2.0, help="take-off duration [s] (default 2)")
    p.add_argument("--goto-s", type=checks.cli_type(checks.number, "--goto-s", low=0.0, low_open=True),
                   default=2.0, help="duration of the flight to the start point [s] (default 2)")
    p.add_argument("--land-s", type=checks.cli_type(checks.number, "--land-s", low=0.0, low_open=True),
                   default=2.5, help="landing duration [s] (default 2.5)")
    p.add_argument("--handover-radius", type=checks.cli_type(checks.number, "--handover-radius", low=0.0,
                                                              low_open=True), default=0.02,
                   help="hand over to the NMPC within this distance of the start point [m] (default 0.02)")
    sim = p.add_argument_group("simulated Crazyflie (--sim)")
    sim.add_argument("--latency", type=checks.cli_type(checks.number, "--latency", low=0.0, high=1.0), default=0.004,
                     help="link latency each way [s] (default 0.004)")
    sim.add_argument("--jitter", type=checks.cli_type(checks.number, "--jitter", low=0.0, high=1.0), default=0.002,
                     help="extra log delay, uniform in [0, JITTER] [s] (default 0.002)")
    sim.add_argument("--loss", type=checks.cli_type(checks.number, "--loss", low=0.0, high=1.0, high_open=True),
                     default=0.0, help="packet loss probability (default 0)")
    sim.add_argument("--clock-scale", type=checks.cli_type(checks.number, "--clock-scale", low=0.0, low_open=True),
                     default=1.0, help="simulated seconds per wall second (default 1: real time)")
    sim.add_argument("--sim-clock", choices=["wall", "simulation"], default="wall",
                     help="wall: the wall clock (scaled by --clock-scale); simulation: the simulated vehicle's own "
                          "time, as fast as this machine can simulate, at most --clock-scale times real time (a busy "
                          "machine slows the flight down instead of making the simulation fall behind; tests)")
    sim.add_argument("--inner-rate", type=checks.cli_type(checks.number, "--inner-rate", low=50.0), default=500.0,
                     help="the simulated inner loop's rate [Hz] (default 500, the Crazyflie's)")
    sim.add_argument("--sim-thrust-gain", type=checks.cli_type(checks.number, "--sim-thrust-gain", low=0.0,
                                                                low_open=True), default=1.0,
                     help="produced / mapped thrust of the simulated vehicle (default 1)")
    sim.add_argument("--sim-fault", action="append", default=[], metavar="KIND@SECONDS[=VALUE]",
                     help="inject a fault (repeatable; see above)")
    sim.add_argument("--sim-link", choices=["direct", "cflib"], default="direct",
                     help="direct: the simulated link (latency, jitter, loss, faults); cflib: cflib's whole stack "
                          "over the emulated firmware (thrust_nmpc/crazyflie/emulator.py) to the same simulated vehicle")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def check_uri(uri: str) -> str:
    """A cflib URI (``scheme://...`` with a scheme cflib has a driver for); exit 2 otherwise."""
    m = re.fullmatch(r"([a-z]+)://(.+)", uri or "")
    if m is None or m.group(1) not in URI_SCHEMES:
        raise ParameterError(f"--uri {uri!r} is not a Crazyflie URI: expected SCHEME://... with SCHEME one of "
                             f"{URI_SCHEMES}, e.g. radio://0/80/2M/E7E7E7E7E7")
    if m.group(1) == "radio" and not re.fullmatch(r"\d+/\d+(/(250K|1M|2M)(/[0-9A-Fa-f]{10})?)?(\?.*)?", m.group(2)):
        raise ParameterError(f"--uri {uri!r}: a radio URI is radio://DONGLE/CHANNEL[/RATE[/ADDRESS]], e.g. "
                             "radio://0/80/2M/E7E7E7E7E7 (RATE 250K, 1M or 2M; ADDRESS 10 hex digits)")
    return uri


def _scenario(args):
    from ..io.scenario_files import load_scenario, scenario_path
    path = scenario_path(args.scenario)
    sc, _ = load_scenario(path)
    changes = {}
    if args.solver:
        changes["solver"] = args.solver
    if args.mode:
        changes["mode"] = args.mode
    if args.solver_option:
        changes["solver_options"] = solver_options(args.solver_option)
    if sc.settings.on_failure == "raise":
        changes["on_failure"] = "shift"          # in flight a failed solve sends the shift action
    if changes:
        sc = sc.with_settings(**changes)
    if sc.controller == "local":
        raise ParameterError(f"{path}: fly needs an NMPC scenario (controller nmpc-t or u-nmpc), not 'local'")
    if sc.settings.delay_steps != 1 and args.send_at == "next":
        print(f"warning: {sc.name} predicts {sc.settings.delay_steps} step(s) of input delay; the station's "
              "--send-at next makes it 1 (delay_compensation = true in the file models it)", file=sys.stderr)
    return path, sc


def _link(args, sc, cfg, clock):
    if args.sim:
        from ..crazyflie.sim_link import LinkQuality, SimulatedLink
        from ..crazyflie.simulator import SimFault, SimParams
        from ..simulation.rotorpy_plant import require_rotorpy
        require_rotorpy()
        plant = sc.plant
        faults = tuple(SimFault.parse(t) for t in args.sim_fault)
        params = SimParams(inner_rate_hz=args.inner_rate, noise_std=tuple(plant.noise_std) if plant else (0.0, 0.0, 0.0),
                           seed=plant.seed if plant else 0, thrust_gain=args.sim_thrust_gain, faults=faults,
                           thrust_map=cfg.thrust_map)
        if args.sim_link == "cflib":
            return _cflib_to_simulator(clock, params, args)
        return SimulatedLink(clock, params, LinkQuality(args.latency, args.jitter, args.loss, seed=params.seed))
    check_uri(args.uri)
    if args.sim_fault:
        raise ParameterError("--sim-fault needs --sim rotorpy (faults are injected into the simulated Crazyflie)")
    from ..crazyflie.cflib_link import CflibLink, require_cflib
    require_cflib()
    return CflibLink(clock, args.uri)


def _cflib_to_simulator(clock, params, args):
    """cflib over the emulated firmware to the simulated vehicle (``--sim-link cflib``)."""
    if args.sim_fault or args.loss or args.latency != 0.004 or args.jitter != 0.002:
        raise ParameterError("--sim-link cflib has no simulated radio: --sim-fault, --latency, --jitter and --loss "
                             "need --sim-link direct")
    from ..crazyflie.cflib_link import CflibLink, require_cflib
    from ..crazyflie.emulator import EmulatedFirmware, register
    from ..crazyflie.simulator import SimulatedCrazyflie
    require_cflib()
    vehicle = SimulatedCrazyflie(clock, params)
    link = CflibLink(clock, register("fly", EmulatedFirmware(vehicle, clock)))
    connect, close = link.connect, link.close

    def connect_and_start(timeout: float = 10.0):
        vehicle.start()
        connect(timeout)

    def close_and_stop():
        try:
            close()
        finally:
            vehicle.stop()
    link.connect, link.close = connect_and_start, close_and_stop
    return link


def run(args) -> int:
    from ..crazyflie.config import load_crazyflie_config
    from ..realtime.clock import Clock, SimulationClock
    from ..station.flight import FlightController, FlightOptions, check_plan, fly
    from ..station.supervisor import SafetyLimits
    setup_logging(verbose=not args.quiet)
    path, sc = _scenario(args)
    cfg = load_crazyflie_config(path)
    if (args.clock_scale != 1.0 or args.sim_clock != "wall") and not args.sim:
        raise ParameterError("--clock-scale and --sim-clock apply to --sim only (a real vehicle flies in real time)")
    limits = SafetyLimits(fence_min=tuple(args.fence[:3]), fence_max=tuple(args.fence[3:]), tilt_max_deg=args.tilt_max,
                          speed_max=args.speed_max, stale_periods=args.stale_periods)
    dt = sc.design.spec.vehicle.dt
    overrun = tuple(int(round(f.at_s / dt)) for f in _faults(args) if f.kind == "solve-overrun")
    options = FlightOptions(reference=tuple(args.reference), steps=args.steps, send_at=args.send_at,
                            dry_run=args.dry_run, dry_run_s=args.dry_run_s, limits=limits, takeoff_s=args.takeoff_s,
                            goto_s=args.goto_s, land_s=args.land_s, handover_radius=args.handover_radius,
                            overrun_steps=overrun)
    check_plan(sc, options)
    clock = SimulationClock(args.clock_scale) if args.sim_clock == "simulation" else Clock(args.clock_scale)
    link = _link(args, sc, cfg, clock)
    out = OutputDir(args.out, "fly " + args.scenario, expect=[f"{path.stem}.csv", f"{path.stem}-samples.csv",
                                                              f"{path.stem}-flight.json"])
    ctrl = None
    if not args.dry_run:
        from ..nmpc.backends.options import validated_options
        validated_options(sc.settings.solver, sc.settings.solver_options)
        print(f"preparing {sc.name} [{sc.controller}, N={sc.horizon}, {sc.settings.mode}, {sc.settings.solver}] ...",
              file=sys.stderr, flush=True)
        ctrl = FlightController(sc.design, sc.settings, state_constraints=sc.state_constraints)
        ctrl.make_step(sc.x0, sc.psi)            # load and warm the solver before the link opens
        ctrl.reset()
    where = args.uri or f"sim://{args.sim}"
    print(f"flying {sc.name} on {where}" + (" (dry run: motors off)" if args.dry_run else ""), file=sys.stderr,
          flush=True)
    res = fly(sc, link, cfg, options, controller=ctrl)
    _write(out, path.stem, res, sc, args)
    report_stale(out, "complete" if res.exit_code == 0 else ("interrupted" if res.exit_code == 130 else "failed"))
    return res.exit_code


def _faults(args):
    from ..crazyflie.simulator import SimFault
    return [SimFault.parse(t) for t in args.sim_fault]


def _write(out, stem, res, sc, args) -> None:
    from ..simulation.metrics import convergence_time
    res.log.to_csv(out.file(f"{stem}.csv"), index=False)
    res.samples.to_csv(out.file(f"{stem}-samples.csv"), index=False)
    conv = convergence_time(res) if len(res.log) > 1 else float("nan")
    report = {"scenario": sc.name, "link": args.uri or f"sim://{args.sim}", "outcome": res.outcome,
              "exit_code": res.exit_code, "convergence_s": conv, "backend": res.backend, "stats": res.stats,
              "events": res.events, "argv": sys.argv[1:]}
    out.file(f"{stem}-flight.json").write_text(json.dumps(report, indent=1, default=float))
    s = res.stats
    print(f"{sc.name}: {res.outcome} (exit {res.exit_code})", file=sys.stderr)
    if s:
        print(f"  {s['steps']} periods, convergence {conv:.2f} s, deadline misses {s['deadline_misses']}, jitter p50/p99 "
              f"{s['jitter_p50_ms']:.2f}/{s['jitter_p99_ms']:.2f} ms, measurement age p50/p99 "
              f"{s['measurement_age_p50_ms']:.1f}/{s['measurement_age_p99_ms']:.1f} ms, solve p50/p99/max "
              f"{s['compute_p50_ms']:.1f}/{s['compute_p99_ms']:.1f}/{s['compute_max_ms']:.1f} ms", file=sys.stderr)
    print(f"  -> {out.path / (stem + '.csv')}, {stem}-samples.csv, {stem}-flight.json", file=sys.stderr)
