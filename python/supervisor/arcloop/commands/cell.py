"""``arcloop cell check``: commission a cell without welding; ``arcloop cell keys``: make its keys.

    arcloop cell check --cell twin|CELL.yaml [--config CELL.yaml] [--json] [--seconds 2]
    arcloop cell keys --out DIR [--host ADDR ...] [--days 3650]

``cell keys`` writes the cell's CA and the mutual-TLS certificate of each process (daemon, supervisor,
twin, viewer) into DIR, every file 0600 (arcloop.bus.certs; docs/reliability.md). Exit 0, 2 when DIR
is a file or cannot be written.

Checks, in order, what a build needs and says for each problem how to fix it in one sentence:

- the controller: reachable over the configured protocol, its mode (PLAY, remote command, servo,
  alarm, error, hold), the tool number the jobs are written with;
- the daemon: alive (its liveliness token), its config digest;
- the state stream the daemon receives (joint states per second);
- the camera the daemon reads: frames per second, bit depth and size against the cell YAML, the
  frame latency on the host clock (host-clock cells), the offset between the last frame's and the
  last joint state's times on the fusion clock.

``--cell twin`` starts the twin (daemon + twin cell) as ``arcloop build`` does, with ``--config`` as the
twin's cell YAML; its controller clock only runs during jobs, so the check runs a wait job (TIMER,
no motion) while it measures. On a real cell nothing is started or moved: the controller and the
camera stream on their own. Exit 0 when everything needed for a build holds, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="cell_command", metavar="{check,keys}", required=True)
    k = sub.add_parser("keys", help="make the cell's CA and the mutual-TLS certificates of its processes")
    k.add_argument("--out", required=True, help="folder to write ca.pem, ca.key and <identity>.pem/.key into")
    k.add_argument("--host", action="append", default=[], help="an address or host name peers dial to reach "
                   "the daemon (repeatable; default 127.0.0.1 and localhost)")
    k.add_argument("--days", type=int, default=3650, help="validity of the certificates (days; default 3650)")
    c = sub.add_parser("check", help="commission a cell without welding: controller, daemon, state stream, camera")
    c.add_argument("--cell", default="twin", help="twin (start the twin, with --config as its cell YAML) or a "
                                                 "cell YAML (a real cell and its running daemon); default: twin")
    c.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    c.add_argument("--seconds", type=float, default=2.0, help="how long the rates are measured (s; default 2)")


def _problem(out: list[dict[str, str]], what: str, fix: str) -> None:
    out.append({"problem": what, "fix": fix})


def _measure(daemon: Any, seconds: float) -> tuple[dict, dict, float]:
    s0, t0 = daemon.status(), time.monotonic()
    time.sleep(seconds)
    s1, t1 = daemon.status(), time.monotonic()
    return s0, s1, t1 - t0


def check(cell: Any, seconds: float, twin: bool) -> dict[str, Any]:
    """The check on an open cell (arcloop.loop.cells.Cell): the report of ``arcloop cell check --json``."""
    from arcloop.bus.keys import Keys
    from arcloop.daemon.link import DaemonLink
    from arcloop.inform.writer import write_dwell_job

    cfg = cell.config
    problems: list[dict[str, str]] = []
    ctl: dict[str, Any] = {"protocol": cfg.controller.protocol, "host": cfg.controller.host, "reachable": False,
                           "tool": cfg.controller.tool}
    client = cell.controller.client
    try:
        st = client.rstats()
        flags = sorted(st.flags)
        ctl.update(reachable=True, flags=flags, play="PLAY" in flags, remote="COMMAND_REMOTE" in flags,
                   servo_on="SERVO_ON" in flags, alarm="ALARM" in flags, error="ERROR" in flags,
                   hold=bool(set(flags) & {"HOLD_PENDANT", "HOLD_EXTERNAL", "HOLD_COMMAND"}))
        if not ctl["play"]:
            _problem(problems, "the controller is not in PLAY mode", "turn the pendant's mode key to PLAY.")
        if not ctl["remote"]:
            _problem(problems, "the controller does not accept remote commands",
                     "select REMOTE on the pendant (and enable the Ethernet/HSES server function).")
        if ctl["alarm"]:
            _problem(problems, "the controller has an active alarm", "find its cause and reset it on the pendant.")
        if ctl["error"]:
            _problem(problems, "the controller reports an error", "clear it on the pendant.")
        if "HOLD_PENDANT" in flags or "HOLD_EXTERNAL" in flags:
            _problem(problems, "the controller is held (pendant or external input)", "release the hold.")
    except Exception as e:  # noqa: BLE001 - every failure is a finding here
        _problem(problems, f"the controller at {cfg.controller.host} does not answer ({e})",
                 f"check the address and that the {cfg.controller.protocol} server is enabled on the controller.")

    keys = Keys(cfg.cell)
    daemon = DaemonLink(cell.session, keys)
    dmn: dict[str, Any] = {"alive": False}
    cam: dict[str, Any] = {"source": cfg.camera.source.kind}
    try:
        if not daemon.wait_alive(10.0):
            _problem(problems, f"no daemon on {keys.daemon_alive}", f"start arcloopd for cell {cfg.cell}.")
            return {"ok": False, "controller": ctl, "camera": cam, "daemon": dmn, "problems": problems}
        dmn["alive"] = True
        wait_job = None
        if twin and ctl["reachable"]:
            # The twin's controller clock runs only during a job: a wait job (no motion) while measuring.
            wait_job = write_dwell_job("ARCLOOP_CHECK", max(2.0, seconds * 50.0), comment="arcloop cell check")
            client.upload_job(wait_job.main, wait_job.files[f"{wait_job.main}.JBI"], replace=True)
            client.svon(True)
            client.start(wait_job.main)
            time.sleep(0.2)
        s0, s1, dt = _measure(daemon, seconds)
        if wait_job is not None:
            try:
                client.hold(True)
                client.svon(False)
                client.hold(False)
            except Exception:  # noqa: BLE001 - the figures are taken; the twin is stopped with the check
                pass
        m0, m1 = s0.get("measurement", {}), s1.get("measurement", {})
        dmn.update(version=s1.get("version"), uptime_s=s1.get("uptime_s"), config=s1.get("config"),
                   config_digest=s1.get("config_digest"), clock=m1.get("clock"))
        rate = (int(m1.get("joint_states", 0)) - int(m0.get("joint_states", 0))) / dt
        ctl["state_rate_hz"] = round(rate, 1)
        if rate < 100.0:
            _problem(problems, f"the daemon receives {rate:.0f} joint states per second (at least 100 are needed)",
                     "check the state stream (MotoPlus application or HSES polling) and the network to the "
                     "daemon's host." if rate > 0 else "start the controller's state stream (MotoPlus application "
                     "or HSES polling) and check controller.state_host/state_port or hses_port.")
        fps = (int(m1.get("frames_in", 0)) - int(m0.get("frames_in", 0))) / dt
        last = m1.get("last_frame", {})
        cam.update(fps=round(fps, 1), bit_depth=last.get("depth_bits"), width=last.get("width"),
                   height=last.get("height"), expected={"fps": cfg.camera.source.fps, "bit_depth":
                   cfg.camera.source.bit_depth, "width": cfg.camera.width, "height": cfg.camera.height})
        gv = s1.get("genicam") or None
        if gv:   # the GigE Vision camera the daemon opened, as Aravis read it back
            info = gv.get("info") or {}
            cam.update(device=gv.get("device"), connected=gv.get("connected"), pixel_format=info.get("pixel_format"),
                       camera_fps=info.get("fps"), packet_size=info.get("packet_size"), gaps=gv.get("gaps"),
                       reconnects=gv.get("reconnects"), incomplete=gv.get("incomplete"))
            if not gv.get("connected"):
                _problem(problems, f"the daemon lost the camera {gv.get('device')} ({gv.get('last_error') or 'no frames'})",
                         "check the camera's power, cable and address (camera.source.uri).")
            if info.get("pixel_format") and info["pixel_format"] != cfg.camera.source.pixel_format:
                _problem(problems, f"the camera streams {info['pixel_format']}, the cell YAML asks "
                         f"{cfg.camera.source.pixel_format}", "set the camera's pixel format or "
                         "camera.source.pixel_format.")
        if fps <= 0:
            _problem(problems, "no camera frames reach the daemon",
                     f"check the camera ({cfg.camera.source.kind} {cfg.camera.source.uri!r}) and its cable.")
        else:
            # (the twin's camera runs on controller time, faster than the wall clock: no rate to compare)
            if not twin and fps < 0.8 * cfg.camera.source.fps:
                _problem(problems, f"the camera delivers {fps:.1f} frames/s, the cell YAML expects "
                         f"{cfg.camera.source.fps:g}", "set the camera's frame rate or camera.source.fps to match.")
            if last.get("depth_bits") != cfg.camera.source.bit_depth:
                _problem(problems, f"frames are {last.get('depth_bits')}-bit, the cell YAML expects "
                         f"{cfg.camera.source.bit_depth}-bit", "set the camera's pixel format (Mono16 for raw "
                         "counts) or camera.source.bit_depth.")
            if (last.get("width"), last.get("height")) != (cfg.camera.width, cfg.camera.height):
                _problem(problems, f"frames are {last.get('width')}x{last.get('height')}, the cell YAML's camera is "
                         f"{cfg.camera.width}x{cfg.camera.height}", "set the camera's ROI or camera.width/height "
                         "(the intrinsics must match the image).")
            if m1.get("clock") == "host":
                cam["latency_s"] = round(float(last.get("arrival_s", 0.0)) - float(last.get("t_s", 0.0)), 4)
            offset = float(last.get("t_s", 0.0)) - float(m1.get("last_state_t_s", 0.0))
            cam["clock_offset_s"] = round(offset, 4)
            # On the twin the fusion clock is the controller's, which runs faster than the host: the same
            # processing lag of the frames is that many more controller seconds.
            limit = 0.5 * (max(1.0, rate / 250.0) if twin and m1.get("clock") == "controller" else 1.0)
            if rate > 0 and abs(offset) > limit:
                _problem(problems, f"the last frame and the last joint state are {offset:+.3f} s apart on the fusion "
                         "clock", "calibrate camera.source.timestamp_offset_s (or check the camera's clock mapping).")
    finally:
        daemon.close()
    return {"ok": not problems, "controller": ctl, "camera": cam, "daemon": dmn, "problems": problems}


def _print_table(report: dict[str, Any]) -> None:
    c, cam, d = report["controller"], report["camera"], report["daemon"]
    rows = [("controller", f"{c.get('protocol', '?')} at {c.get('host', '?')}: "
                           f"{'reachable' if c.get('reachable') else 'NOT reachable'}"
                           + (f", flags {', '.join(c['flags'])}" if c.get("flags") else ""))]
    if c.get("reachable") or d.get("alive"):
        rows += [("tool", str(c.get("tool"))),
                 ("state rate", f"{c.get('state_rate_hz', 'n/a')} Hz"),
                 ("daemon", ("alive" if d.get("alive") else "NOT alive")
                  + (f", {d.get('version')}, clock {d.get('clock')}" if d.get("alive") else "")),
                 ("camera", f"{cam.get('source', '?')}"
                            + (f" {cam['device']}" if cam.get("device") else "")
                            + f": {cam.get('fps', 'n/a')} frames/s, {cam.get('bit_depth')}-bit, "
                            f"{cam.get('width')}x{cam.get('height')}"),
                 ("clock offset", f"{cam.get('clock_offset_s', 'n/a')} s (last frame - last joint state)")]
    for k, v in rows:
        print(f"  {k:14s} {v}")
    for p in report["problems"]:
        print(f"  PROBLEM: {p['problem']}: {p['fix']}")
    print("  ok: everything a build needs holds" if report["ok"] else f"  {len(report['problems'])} problem(s)")


def _keys(args: argparse.Namespace) -> int:
    from arcloop.bus.certs import DEFAULT_SANS, IDENTITIES, KeysError, make_cell_keys

    if args.days < 1:
        print(f"arcloop cell keys: --days: expected a positive number of days, got {args.days}", file=sys.stderr)
        return 2
    try:
        keys = make_cell_keys(args.out, sans=tuple(args.host) or DEFAULT_SANS, days=args.days)
    except KeysError as e:
        print(f"arcloop cell keys: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"folder": str(keys.folder), "ca": str(keys.ca),
                      "identities": {i: {"certificate": str(keys.certificate(i)), "private_key": str(keys.private_key(i))}
                                     for i in IDENTITIES}}))
    return 0


def run(args: argparse.Namespace) -> int:
    if args.cell_command == "keys":
        return _keys(args)
    from arcloop.cli import DEFAULT_CELL_CONFIG
    from arcloop.loop.cells import RealCell, TwinOptions, open_cell

    twin = args.cell == "twin"
    with tempfile.TemporaryDirectory(prefix="arcloop-cell-check-") as tmp:
        cell = None
        try:
            if twin:
                from arcloop.config.part import load_part
                from arcloop.config.process import load_process
                from arcloop.plan.planner import plan_part
                from arcloop.util.paths import CONFIG_DIR

                plan = plan_part(load_part(CONFIG_DIR / "parts" / "bent_tube_45.yaml"),
                                 load_process(CONFIG_DIR / "process" / "er4043_160ipm_hot.yaml"))
                plan_path = Path(tmp) / "plan.npz"
                plan.save(plan_path)
                # The check measures the streams during a wait job: the dwell at the twin's usual pace (a
                # faster dwell would end the job, and the stream, within the measurement).
                opts = TwinOptions(config=args.config if args.config != DEFAULT_CELL_CONFIG else None,
                                   dwell_speedup=1.0)
                cell = open_cell("twin", Path(tmp) / "run", plan_path, None, opts)
            else:
                cell = RealCell.join(args.cell)
            report = check(cell, args.seconds, twin)
        except Exception as e:  # noqa: BLE001 - a cell that cannot be opened is the finding
            report = {"ok": False, "controller": {"reachable": False}, "camera": {}, "daemon": {"alive": False},
                      "problems": [{"problem": f"the cell could not be opened: {e}",
                                    "fix": "check the cell YAML's addresses and that the daemon runs."}]}
        finally:
            if cell is not None:
                cell.close()
    if args.json:
        print(json.dumps(report))
    else:
        _print_table(report)
    return 0 if report["ok"] else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(1)
