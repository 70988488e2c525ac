"""``arcloop twin``: the digital twin's parts.

- ``arcloop twin dx200 [--host 127.0.0.1] [--ftp-port 0] [--command-port 0] [--hses-port 0]
  [--hses-file-port 0] [--state-to HOST:PORT] [--time-scale 1] [--jobs-dir DIR]``: the DX200 controller
  emulator. Serves FTP (jobs into JOB), the port-80 command protocol, HSES (UDP robot control and file
  control; ``--hses-port none`` turns it off) and the UDP state stream; a port of 0 picks a free one. Once
  ready it prints one JSON line on stdout: ``{"ready": true, "host": ..., "ftp_port": ...,
  "command_port": ..., "hses_port": ..., "hses_file_port": ..., "state_to": "HOST:PORT" | null,
  "jobs_dir": ..., "time_scale": ..., "pid": ...}`` (no HSES ports with ``--hses-port none``); it runs
  until SIGINT / SIGTERM and then stops cleanly.
- ``arcloop twin run --plan PLAN [--connect EP] [--state-to HOST:PORT] [--time-scale 20] [--fps 30]
  [--plant YAML] [--state NPZ] [--seed 0] [--fault KIND@LAYER ...] [--fault-record PATH]
  [--hses-port 0] [--hses-file-port 0]``: the twin cell (emulator + plant + camera); prints one JSON ready
  line with its ports (``ftp_port``, ``command_port``, ``hses_port``, ``hses_file_port``). ``--fault`` (repeatable)
  arms a fault for a layer's weld job (:mod:`arcloop.twin.faults`: alarm, pendant-hold, estop,
  state-loss, camera-loss, ftp-refuse); ``--fault-record`` is the JSON list the fired ones are appended
  to, and faults already in it are not armed again (a resumed build does not repeat them).
- ``arcloop twin calibrate``: fits the twin's deposition plant to the real builds, writes
  ``config/twin/plant.calibrated.yaml`` (atomically; the committed ``config/twin/plant.yaml`` only with
  ``--overwrite``; an existing file is never replaced without it) and prints the fit quality against the real runs and a
  cross-validation (fit on two builds, predict the third's per-layer RMS error).
- ``arcloop twin validate --out DIR [--data DIR] [--law linear|saturating|both] [--draws 40] [--level 0.9]
  [--max-evals 400] [--sim-draws 20] [--no-profiles]``: leave-one-run-out validation of the plant with bootstrap prediction
  intervals (:mod:`arcloop.twin.validate`); writes ``DIR/validation.json`` and ``DIR/validation.md``
  (atomically). Exit 2 on a missing data folder or a bad CSV.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="twin_command", metavar="{dx200,calibrate,validate,run}", required=True)
    r = sub.add_parser("run", help="the twin cell: emulator + plant + IR camera (what `arcloop build --cell twin` starts)")
    r.add_argument("--plan", required=True, help="the plan file (arcloop plan / arcloop build write it)")
    r.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to connect to (the daemon's)")
    r.add_argument("--state-to", default=None, metavar="HOST:PORT", help="where the UDP state stream goes")
    r.add_argument("--time-scale", type=float, default=20.0,
                   help="upper bound of controller seconds per wall second (default 20; the camera paces the clock)")
    r.add_argument("--dwell-speedup", type=float, default=100.0,
                   help="a dwell (a TIMER with the arc off: an interpass wait) runs this many times faster than "
                        "--time-scale (default 100; 1: as fast as the rest)")
    r.add_argument("--fps", type=float, default=30.0, help="camera frames per controller second (default 30)")
    r.add_argument("--renderer", choices=("auto", "core", "python"), default="auto",
                   help="what draws the camera's frames: the C++ core (auto: when built) or the NumPy reference")
    r.add_argument("--plant", default=None, help="plant parameters (default: config/twin/plant.yaml)")
    r.add_argument("--state", default=None, help="restore the part from this plant state (npz)")
    r.add_argument("--seed", type=int, default=0, help="random seed of the plant and the camera")
    r.add_argument("--fault", action="append", default=[], type=_fault_arg, metavar="KIND@LAYER",
                   help="fail once mid-layer in that layer's weld job (repeatable); KIND: alarm, pendant-hold, "
                        "estop, state-loss, camera-loss, ftp-refuse")
    r.add_argument("--camera-truth", default=None, metavar="PATH",
                   help="the twin's true camera chain (JSON): read when the file exists, else drawn and written "
                        "there (default: drawn, not written)")
    r.add_argument("--camera-errors", choices=("drawn", "none"), default="drawn",
                   help="drawn: realistic calibration errors and IR scene effects; none: the ideal camera")
    r.add_argument("--frame-drop", type=float, default=None, metavar="F",
                   help="fraction of frames not delivered (default: drawn)")
    r.add_argument("--camera-offset", type=float, default=None, metavar="S",
                   help="the camera's stamp minus the controller's time, s (default: drawn)")
    r.add_argument("--fault-record", default=None, metavar="PATH",
                   help="JSON list the fired faults are appended to; faults already in it are not armed again")
    _hses_arguments(r)
    d = sub.add_parser("dx200", help="run the DX200 controller emulator (FTP, port-80 commands, UDP state)")
    d.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    d.add_argument("--ftp-port", type=int, default=0, help="FTP port (0: a free one)")
    d.add_argument("--command-port", type=int, default=0, help="remote command port, 80 on a real DX200 (0: free)")
    _hses_arguments(d)
    d.add_argument("--state-to", default="127.0.0.1:11000", metavar="HOST:PORT",
                   help="where the UDP state stream goes (default 127.0.0.1:11000; 'none' for no stream)")
    d.add_argument("--time-scale", type=float, default=1.0, help="controller seconds per wall second (default 1)")
    d.add_argument("--jobs-dir", default=None, help="the controller's JOB directory (default: a temporary one)")
    c = sub.add_parser("calibrate", help="fit config/twin/plant.yaml to the real builds")
    c.add_argument("--data", default=None, help="folder with the rpi_bent_tube CSVs (default: fixtures/rpi_bent_tube, the real builds "
                        "shipped with the repository)")
    c.add_argument("--out", default=None, help="plant parameters to write (default: config/twin/plant.calibrated.yaml, "
                   "a new file beside the committed plant.yaml; with --overwrite: config/twin/plant.yaml)")
    c.add_argument("--overwrite", action="store_true", help="replace an existing file: without --out, the committed "
                   "config/twin/plant.yaml every twin build uses")
    c.add_argument("--window", type=int, default=15, help="layers per windowed replay (default: 15)")
    c.add_argument("--max-evals", type=int, default=400, help="least-squares evaluations per fit (default: 400)")
    c.add_argument("--no-cross-validation", action="store_true", help="skip the leave-one-build-out check")
    c.add_argument("--hotness-law", choices=("linear", "saturating"), default="linear",
                   help="how the thermal energy gives the hotness (default: linear; see PlantParams.hotness_law)")
    v = sub.add_parser("validate", help="leave-one-run-out validation of the plant with prediction intervals")
    v.add_argument("--out", required=True, help="folder for validation.json and validation.md")
    v.add_argument("--data", default=None, help="folder with the rpi_bent_tube CSVs (default: fixtures/rpi_bent_tube; "
                   "/work/shared/data/rpi_bent_tube adds the IR avg_temp column)")
    v.add_argument("--law", choices=("linear", "saturating", "both"), default="both",
                   help="hotness law(s) to validate (default: both, compared)")
    v.add_argument("--draws", type=int, default=40, help="bootstrap draws per held-out run (default: 40)")
    v.add_argument("--level", type=float, default=0.9, help="prediction interval level (default: 0.9)")
    v.add_argument("--window", type=int, default=15, help="layers per windowed replay in the fits (default: 15)")
    v.add_argument("--max-evals", type=int, default=400, help="least-squares evaluations per fit (default: 400)")
    v.add_argument("--layers", type=int, default=None, help="only the first N layers of every run (quick checks)")
    v.add_argument("--sim-draws", type=int, default=20, help="simulated builds of each held-out case with the "
                   "controller in the loop (default: 20; 0: none)")
    v.add_argument("--no-profiles", action="store_true", help="skip the stand-off and inter-layer time refits")


def _port_arg(text: str) -> int | None:
    if text.lower() == "none":
        return None
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port < 65536:
        raise argparse.ArgumentTypeError(f"expected a UDP port 0..65535 (0: a free one) or none, got {text!r}")
    return port


def _hses_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hses-port", type=_port_arg, default=0, metavar="PORT",
                   help="HSES robot-control UDP port, 10040 on a real DX200 (0: free; none: no HSES)")
    p.add_argument("--hses-file-port", type=_port_arg, default=0, metavar="PORT",
                   help="HSES file-control UDP port, 10041 on a real DX200 (0: free)")


def _fault_arg(text: str):
    from arcloop.twin.faults import parse_fault

    try:
        return parse_fault(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def run(args: argparse.Namespace) -> int:
    if args.twin_command == "calibrate":
        return _run_calibrate(args)
    if args.twin_command == "validate":
        return _run_validate(args)
    if args.twin_command == "run":
        return _run_cell(args)
    return _run_dx200(args)


def _run_cell(args: argparse.Namespace) -> int:
    import dataclasses
    import json
    import os
    import signal
    import sys
    import threading
    import time

    from arcloop.bus.session import open_session
    from arcloop.config.cell import load_cell_config
    from arcloop.util.paths import CONFIG_DIR
    from arcloop.plan.planner import Plan
    from arcloop.twin.cell import TwinCell, TwinSettings
    from arcloop.twin.dx200.emulator import parse_host_port
    from arcloop.twin.plant import load_plant_params

    # The emulator's clock thread is busy while a job runs; the threads that answer the supervisor (FTP,
    # commands, HSES) wait for the GIL up to the switch interval per reply (5 ms by default: each job's
    # START, polls and upload paid it many times over). 0.5 ms keeps them responsive.
    sys.setswitchinterval(0.0005)
    cfg = load_cell_config(args.config)
    from arcloop.loop.cells import TwinOptions
    from arcloop.twin.camera_truth import CameraTruth, draw_camera_truth

    opts = TwinOptions(seed=args.seed, frame_drop_fraction=args.frame_drop, camera_time_offset_s=args.camera_offset,
                       camera_errors=args.camera_errors)
    problems = [p.replace("--twin-frame-drop", "--frame-drop").replace("--twin-camera-offset", "--camera-offset")
                .replace("--twin-camera-errors", "--camera-errors") for p in opts.problems()]
    if problems:
        for problem in problems:
            print(f"arcloop twin run: error: {problem}", file=sys.stderr)
        return 2
    truth_path = Path(args.camera_truth) if args.camera_truth else None
    try:
        if truth_path is not None and truth_path.is_file():   # the build's camera (a resumed build: the same one)
            truth = CameraTruth.read(truth_path)
        else:
            truth = draw_camera_truth(cfg.camera, args.seed, args.camera_errors, frame_drop_fraction=args.frame_drop,
                                      camera_time_offset_s=args.camera_offset)
            if truth_path is not None:
                truth.write(truth_path)
    except (ValueError, OSError) as e:
        print(f"arcloop twin run: error: --camera-truth: {e}", file=sys.stderr)
        return 2
    plan = Plan.load(args.plan)
    params = load_plant_params(args.plant or CONFIG_DIR / "twin" / "plant.yaml")
    state_to = parse_host_port(args.state_to) if args.state_to else None
    # --connect: a client of the daemon's endpoint, with the keys of the cell YAML (mutual TLS on a tls/ cell).
    zcfg = dataclasses.replace(cfg.zenoh, mode="client", connect=args.connect, listen=[],
                               multicast_scouting=False) if args.connect else cfg.zenoh
    session = open_session(zcfg, identity="twin", cell=cfg.cell)
    # A flag, not a threading.Event: the handler runs on the main thread, and Event.set() there can
    # deadlock on the lock of the Event.wait() it interrupted (a twin that outlived its killed build).
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    try:
        twin = TwinCell(cfg, plan, params, session, state_to,
                        TwinSettings(time_scale=args.time_scale, fps=args.fps, seed=args.seed, renderer=args.renderer,
                                     camera_truth=truth, dwell_speedup=args.dwell_speedup),
                        state_file=Path(args.state) if args.state else None, faults=args.fault,
                        fault_record=Path(args.fault_record) if args.fault_record else None)
    except ValueError as e:   # a fault record that is not one
        print(f"arcloop twin run: error: {e}", file=sys.stderr)
        session.close()
        return 2
    try:
        twin.emu.set_hses_ports(args.hses_port, args.hses_file_port or 0)
        ports = twin.start()
        print(json.dumps({"ready": True, **ports, "pid": os.getpid(), "time_scale": args.time_scale}), flush=True)
        while not stop:
            time.sleep(0.2)
    finally:
        # Bounded clean-up: with the daemon (the cell's router) gone, a blocked frame publication
        # or the session close can wait for Zenoh's lease; the twin holds nothing to flush (its part
        # state lives in the supervisor's build store), so it leaves after 3 s whatever happens.
        def cleanup() -> None:
            twin.stop()
            session.close()

        t = threading.Thread(target=cleanup, daemon=True)
        t.start()
        t.join(3.0)
        # Leave now either way: the interpreter's own exit would wait for other threads and for Zenoh's
        # shutdown, which can hang once the router (the daemon) is gone -- a twin outliving its build.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)


def _run_dx200(args: argparse.Namespace) -> int:
    import json
    import os
    import signal
    import sys
    import time

    from arcloop.twin.dx200.emulator import Dx200Emulator, parse_host_port

    state_to = None
    if args.state_to and args.state_to.lower() != "none":
        try:
            state_to = parse_host_port(args.state_to)
        except ValueError as e:
            print(f"arcloop twin dx200: error: --state-to: {e}", file=sys.stderr)
            return 2
    if not args.time_scale > 0:
        print(f"arcloop twin dx200: error: --time-scale must be > 0, got {args.time_scale}", file=sys.stderr)
        return 2
    # A flag, not a threading.Event: the handler runs on the main thread, and Event.set() there can
    # deadlock on the lock of the Event.wait() it interrupted (a twin that outlived its killed build).
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    emu = Dx200Emulator(host=args.host, ftp_port=args.ftp_port, command_port=args.command_port, state_to=state_to,
                        time_scale=args.time_scale, jobs_dir=args.jobs_dir, hses_port=args.hses_port,
                        hses_file_port=args.hses_file_port or 0)
    try:
        ports = emu.start()
    except OSError as e:
        print(f"arcloop twin dx200: error: cannot bind: {e}", file=sys.stderr)
        emu.stop()
        return 1
    try:
        print(json.dumps({"ready": True, "host": args.host, **ports,
                          "state_to": f"{state_to[0]}:{state_to[1]}" if state_to else None,
                          "jobs_dir": str(emu.jobs_dir), "time_scale": emu.time_scale, "pid": os.getpid()}),
              flush=True)
        while not stop:
            time.sleep(0.2)
    finally:
        emu.stop()
    return 0


def _real_data(args: argparse.Namespace, command: str) -> Path | None:
    """The folder of the real builds' CSVs (``--data``, default the project's fixtures), or None after
    saying why on stderr."""
    from arcloop.util.paths import REAL_RUNS_DIR

    data = Path(args.data) if args.data else REAL_RUNS_DIR
    if not data.is_dir():
        print(f"arcloop twin {command}: error: {data}: no such folder (expected the rpi_bent_tube CSVs)",
              file=sys.stderr)
        return None
    return data


def _run_calibrate(args: argparse.Namespace) -> int:
    import yaml

    from arcloop.config import schema
    from arcloop.twin.calibrate import calibrate
    from arcloop.util.paths import CONFIG_DIR
    from arcloop.twin.plant import write_atomic

    data = _real_data(args, "calibrate")
    if data is None:
        return 2
    # checked before the fit (minutes): the committed plant is replaced only when asked
    out = Path(args.out) if args.out else CONFIG_DIR / "twin" / ("plant.yaml" if args.overwrite
                                                                 else "plant.calibrated.yaml")
    if out.exists() and not args.overwrite:
        print(f"arcloop twin calibrate: error: {out} exists: give --overwrite to replace it, or another --out",
              file=sys.stderr)
        return 2
    try:
        params, _ = calibrate(data, window=args.window, cross_validate=not args.no_cross_validation,
                              max_nfev=args.max_evals, hotness_law=args.hotness_law)
    except ValueError as e:
        print(f"arcloop twin calibrate: error: {e}", file=sys.stderr)
        return 2
    header = ("# The twin's deposition plant, fitted by `arcloop twin calibrate` on the real bent-tube builds\n"
              f"# ({data.name}: open_loop_hot_model, closed_loop_cold_model, closed_loop_hot_model,\n"
              "# cold_calibration). Keys: see arcloop/twin/plant.py PlantParams. Regenerate, do not edit.\n")
    write_atomic(out, (header + yaml.safe_dump(schema.to_dict(params), sort_keys=False)).encode())
    print(f"wrote {out}")
    if out.resolve() != (CONFIG_DIR / "twin" / "plant.yaml").resolve():
        print(f"  the twin still uses {CONFIG_DIR / 'twin' / 'plant.yaml'}: compare, then run again with --overwrite "
              f"(or copy the file) to use the new fit")
    return 0


def _run_validate(args: argparse.Namespace) -> int:
    import json

    from arcloop.twin.calibrate import _plain
    from arcloop.twin.plant import write_atomic
    from arcloop.twin.validate import markdown, validate

    data = _real_data(args, "validate")
    if data is None:
        return 2
    if args.draws < 2 or not 0.0 < args.level < 1.0 or (args.layers is not None and args.layers < 12):
        print("arcloop twin validate: error: expected --draws >= 2, 0 < --level < 1, --layers >= 12",
              file=sys.stderr)
        return 2
    laws = ("linear", "saturating") if args.law == "both" else (args.law,)
    try:
        report = validate(data, laws=laws, window=args.window, max_nfev=args.max_evals, draws=args.draws,
                          level=args.level, profiles=not args.no_profiles, layers=args.layers,
                          sim_draws=args.sim_draws)
    except ValueError as e:
        print(f"arcloop twin validate: error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "validation.json", (json.dumps(_plain(report), indent=1) + "\n").encode())
    write_atomic(out / "validation.md", markdown(report).encode())
    print(f"wrote {out / 'validation.json'} and {out / 'validation.md'}")
    return 0
