"""The cells a build runs on, behind one interface: the twin (started here) or a real DX200 cell (joined).

A :class:`Cell` gives the build a Zenoh session on the cell, its config, the controller link the
sequencer drives and, for the twin only, the twin link (the part's state and its ground truth).
``LoopbackTwin.start`` starts the daemon and the twin cell process on loopback, on free ports; every
process started here dies with the supervisor (PR_SET_PDEATHSIG), so a killed supervisor never
leaves a twin welding on its own. ``RealCell.join`` points at a real controller and an already
running daemon (cell YAML).
"""
from __future__ import annotations

import dataclasses
import json
import math
import secrets
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import yaml

from arcloop.bus.keys import Keys
from arcloop.bus.certs import make_cell_keys
from arcloop.bus.session import open_session
from arcloop.config import schema
from arcloop.config.cell import CellConfig, LiveConfig, load_cell_config
from arcloop.daemon.process import DaemonError, DaemonProcess, die_with_parent
from arcloop.loop.job_watch import HealthCheck, JobVerdict, watch_job
from arcloop.loop.sequencer import Paused
from arcloop.util.atomic import write_bytes as atomic_write_bytes
from arcloop.util.netutil import free_tcp_port, free_udp_port
from arcloop.util.paths import CONFIG_DIR, repo_path


@dataclass
class TwinOptions:
    """How the twin runs (ignored on a real cell)."""

    time_scale: float = 20.0     #: upper bound of controller seconds per wall second
    fps: float = 30.0            #: camera frames per controller second
    dwell_speedup: float = 100.0  #: a dwell (TIMER, arc off: an interpass wait) runs this many times faster
    seed: int = 0                #: random seed of the plant and the camera
    faults: list[str] = field(default_factory=list)   #: KIND@LAYER faults to inject (arcloop.twin.faults)
    config: str | None = None    #: the twin's cell YAML (default config/cell.yaml; config/cells/twin_stock.yaml: HSES + GenICam)
    renderer: str = "auto"       #: what draws the twin camera's frames: auto | core (C++) | python (NumPy reference)
    #: the twin camera's frame-drop fraction (None: drawn per build; arcloop.twin.camera_truth)
    frame_drop_fraction: float | None = None
    #: the twin camera's stamp minus the controller's time of the same instant, s (None: drawn per build)
    camera_time_offset_s: float | None = None
    #: "drawn": the twin's true camera chain differs from the configured one (drawn from the calibration
    #: spreads, seeded by ``seed``) and the IR scene has its effects; "none": the ideal camera
    camera_errors: str = "drawn"
    #: "configured": the daemon gets the cell YAML's camera (a real cell's case); "true": the twin's true
    #: intrinsics, distortion and hand-eye (what a perfect calibration would give it)
    daemon_camera: str = "configured"
    #: the build's arcloop.live.session.LiveOptions (None: the config's live section as it is): the daemon's
    #: previews follow what the build keeps (no live view: only the recording's frames)
    live: Any = None

    def problems(self) -> list[str]:
        """What is wrong with these options (each naming its command-line option), before anything starts."""
        import math

        out = []
        if not (math.isfinite(self.time_scale) and 0.1 <= self.time_scale <= 1000.0):
            out.append(f"--time-scale: expected 0.1..1000 controller seconds per wall second, got {self.time_scale}")
        if not (math.isfinite(self.dwell_speedup) and 1.0 <= self.dwell_speedup <= 1000.0):
            out.append(f"--dwell-speedup: expected 1..1000 (times --time-scale), got {self.dwell_speedup}")
        if not (math.isfinite(self.fps) and 1.0 <= self.fps <= 1000.0):
            out.append(f"--fps: expected 1..1000 frames per controller second, got {self.fps}")
        if not 0 <= self.seed < 2**32:
            out.append(f"--seed: expected 0..{2**32 - 1}, got {self.seed}")
        from arcloop.twin.camera_truth import CAMERA_ERRORS

        f = self.frame_drop_fraction
        if f is not None and not (isinstance(f, (int, float)) and math.isfinite(f) and 0.0 <= f <= 0.9):
            out.append(f"--twin-frame-drop: expected a fraction of frames 0..0.9, got {f}")
        o = self.camera_time_offset_s
        if o is not None and not (isinstance(o, (int, float)) and math.isfinite(o) and abs(o) <= 1.0):
            out.append(f"--twin-camera-offset: expected a camera-to-controller offset of -1..1 s, got {o}")
        if self.camera_errors not in CAMERA_ERRORS:
            out.append(f"--twin-camera-errors: expected one of {', '.join(CAMERA_ERRORS)}, got {self.camera_errors!r}")
        if self.daemon_camera not in ("configured", "true"):
            out.append(f"daemon_camera: expected 'configured' or 'true', got {self.daemon_camera!r}")
        if self.config is not None:
            if not repo_path(self.config).is_file():
                out.append(f"--config: {self.config}: no such file")
            else:
                from arcloop.config.schema import ConfigError

                try:
                    load_cell_config(repo_path(self.config))
                except ConfigError as e:
                    out.append(str(e))
        return out


def with_cell_limits(client: Any, config: CellConfig) -> dict[str, Any]:
    """The machine limits of the cell's own URDF (its config's ``urdf``), which the client validates every job
    it uploads against, not the repository's: a cell whose machines have narrower limits refuses the job before
    it is sent. Read once here, for the client and (returned) the build's job writer: a client without limits
    parses the URDFs again for each upload (half of a layer's upload on the twin in a py-spy profile)."""
    from arcloop.dx200.joint_limits import load_machine_limits
    from arcloop.inform import ValidationConfig

    limits = load_machine_limits(repo_path(config.urdf))
    base = client.validation if client.validation is not None else ValidationConfig()
    client.validation = dataclasses.replace(base, limits=limits)
    return limits


class ControllerLink:
    """The sequencer's controller: check it is fit to start, upload a layer's jobs, run one job and say how
    it ended (:func:`arcloop.loop.job_watch.watch_job`), and stop the robot (HOLD, then servo off)."""

    def __init__(self, client: Any, poll_s: float = 0.02) -> None:
        self.client = client
        self.poll_s = poll_s

    def prepare(self) -> None:
        """Before a build's first job: release the HOLD a previous stop left on; an alarm, an error or a
        pendant hold is the operator's to clear (raises Paused saying so)."""
        st = self.client.rstats()
        flags = st.flags
        if "ALARM" in flags:
            alarm = None
            try:
                alarm = self.client.read_alarm()
            except Exception:
                pass
            raise Paused(f"the controller has an active alarm{(' ' + alarm) if alarm else ''}: find its cause, "
                         f"reset it on the pendant, then resume")
        if "ERROR" in flags:
            raise Paused("the controller reports an error: clear it on the pendant (CANCEL), then resume")
        if "HOLD_PENDANT" in flags or "HOLD_EXTERNAL" in flags:
            raise Paused("the controller is held (pendant or external hold input): release the hold, then resume")
        if "HOLD_COMMAND" in flags:
            self.client.hold(False)   # our own HOLD from the stop that paused the build

    def upload(self, files: dict[str, str]) -> None:
        many = getattr(self.client, "upload_jobs", None)
        if many is not None:   # FTP: every file of the layer validated, then sent over one login
            many(files, replace=True)
            return
        for name, text in files.items():
            self.client.upload_job(name, text, replace=True)

    def run_job(self, name: str, end_line: int, timeout_s: float, health: HealthCheck | None = None,
                wake: Callable[[float], bool] | None = None) -> JobVerdict:
        return watch_job(self.client, name, end_line, timeout_s, health, poll_s=self.poll_s, wake=wake)

    def stop(self) -> dict[str, Any]:
        """HOLD, then servo off, then RSTATS to confirm; every command and reply is returned
        (``{"commands": [...], "confirmed": bool}``). Never raises: it is called on the way out of a fault."""
        from arcloop.dx200.client import Dx200Error, Dx200Refused

        c = self.client
        steps: list[dict[str, Any]] = []

        def send(label: str, fn: Callable[[], Any]) -> Any:
            for attempt in (1, 2):
                try:
                    reply = fn()
                    steps.append({"command": label, "reply": str(reply), "ok": True})
                    return reply
                except Dx200Refused as e:
                    steps.append({"command": label, "reply": e.reply, "ok": False})
                    return None
                except Dx200Error as e:  # the connection broke: reconnect once and send again
                    steps.append({"command": label, "reply": f"error: {e}", "ok": False})
                    if attempt == 2:
                        return None
                    try:
                        c.connect()
                    except Exception as e2:
                        steps.append({"command": "CONNECT", "reply": f"error: {e2}", "ok": False})
                        return None
                except Exception as e:  # noqa: BLE001 - recorded, never raised on this path
                    steps.append({"command": label, "reply": f"error: {e}", "ok": False})
                    return None
            return None

        send("HOLD 1", lambda: c.hold(True))
        send("SVON 0", lambda: c.svon(False))
        st = send("RSTATS", c.rstats)
        confirmed = st is not None and not st.running and not st.servo_on
        if st is not None:
            steps[-1]["flags"] = sorted(st.flags)
        return {"commands": steps, "confirmed": bool(confirmed)}

    def servo_off(self) -> None:
        """At the end of a finished build: servo off (nothing is moving)."""
        self.client.svon(False)


class TwinLink:
    """The sequencer's view of the twin: the part's state and stand-off flags (over Zenoh)."""

    def __init__(self, session: Any, keys: Keys) -> None:
        self.session = session
        self.keys = keys

    def _get(self, key: str) -> bytes:
        errors = []
        for reply in self.session.get(key, timeout=10.0):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            errors.append(reply.err.payload.to_bytes().decode(errors="replace"))
        # The daemon is the cell's router: when it is gone the twin cannot be reached either.
        raise Paused(f"the twin did not answer {key} ({'; '.join(errors) or 'no reply'}): "
                     f"is the daemon (the cell's Zenoh router) gone?")

    def part_state(self) -> bytes:
        return self._get(self.keys.twin_state)

    def status(self) -> dict:
        return json.loads(self._get(self.keys.twin_status))

    def standoff(self, layer: int) -> tuple[float, float] | None:
        """(the plant's max CTWD on the layer, its limit) in mm when the layer went past the limit, else None."""
        st = self.status()
        ctwd = st["standoff_flags"].get(str(layer))
        if ctwd is None:
            return None
        return float(ctwd), float(st["standoff_limit_mm"])


class Cell(Protocol):
    """What a build needs of a cell, twin or real."""

    config: CellConfig
    session: Any
    controller: ControllerLink
    twin: TwinLink | None
    #: the machine limits of the cell's URDF (arcloop.dx200.joint_limits): the client's and the writer's
    limits: dict[str, Any]

    def close(self) -> None: ...


class RealCell:
    """A real cell: its controller (cell YAML ``controller:``) and a daemon already running on it."""

    def __init__(self, config: CellConfig, session: Any, client: Any) -> None:
        self.config = config
        self.session = session
        self.client = client
        self.limits = with_cell_limits(client, config)
        self.controller = ControllerLink(client, config.safety.poll_s)
        self.twin: TwinLink | None = None

    @classmethod
    def join(cls, cell_yaml: str | Path) -> "RealCell":
        from arcloop.dx200.client import Dx200Client

        cfg = load_cell_config(cell_yaml)
        session = open_session(cfg, identity="supervisor")
        if cfg.controller.protocol == "hses":
            from arcloop.dx200.hses_client import HsesClient

            client: Any = HsesClient.from_config(cfg.controller)
        else:
            client = Dx200Client.from_config(cfg.controller)
        try:
            client.connect()
        except Exception:
            session.close()
            raise
        return cls(cfg, session, client)

    def close(self) -> None:
        try:
            self.client.close()
        except Exception:
            pass
        self.session.close()


class LoopbackTwin:
    """The twin on loopback: the daemon (the cell's Zenoh router) and the twin cell process
    (DX200 emulator, plant, IR camera), both started and stopped here."""

    def __init__(self) -> None:
        self.config: CellConfig | None = None
        self.session: Any = None
        self.client: Any = None
        self.limits: dict[str, Any] = {}   # the cell URDF's, once open() has the client
        self.controller: ControllerLink | None = None
        self.twin: TwinLink | None = None
        self.daemon_proc: DaemonProcess | None = None
        self.twin_proc: subprocess.Popen | None = None
        self._twin_log: Any = None
        self._genicam = False
        self._gvcp_lock: Any = None

    @classmethod
    def start(cls, run_dir: Path, plan_path: Path, part_state: bytes | None, opts: TwinOptions) -> "LoopbackTwin":
        cell = cls()
        try:
            cell._start(run_dir, plan_path, part_state, opts)
        except BaseException:
            cell.close()
            raise
        return cell

    def _start(self, run: Path, plan_path: Path, part_state: bytes | None, opts: TwinOptions) -> None:
        from arcloop.dx200.client import Dx200Client

        base = load_cell_config(repo_path(opts.config) if opts.config else CONFIG_DIR / "cell.yaml")
        port, udp = free_tcp_port(), free_udp_port()
        data = schema.to_dict(base)
        # The daemon is the cell's Zenoh router: the supervisor and the twin are its clients, so
        # everything routes through it (and any other client on the machine can join the cell).
        # Mutual TLS with keys made for this build (run/keys): only this build's processes hold a
        # certificate of its CA, and the daemon's access control gives each its part (docs/reliability.md).
        keys = make_cell_keys(run / "keys", cell=base.cell)
        tls = {"ca_certificate": str(keys.ca), "certificate": str(keys.folder / "{identity}.pem"),
               "private_key": str(keys.folder / "{identity}.key")}
        endpoint = f"tls/127.0.0.1:{port}"
        data["zenoh"] = {"mode": "router", "listen": [endpoint], "connect": [],
                         "multicast_scouting": False, "retry_max_ms": 1000, "tls": tls}
        # The twin's controller is not anonymous: a login made for this build (only its config files,
        # 0600, hold it), on 127.0.0.1 only.
        data["controller"].update({"kind": "twin", "host": "127.0.0.1", "state_host": "127.0.0.1", "state_port": udp,
                                   "ftp_user": "arcloop", "ftp_password": secrets.token_urlsafe(18)})
        hses = base.controller.protocol == "hses"
        if hses:   # the daemon polls the twin's HSES server: its ports are chosen here, before both start
            data["controller"].update({"hses_port": free_udp_port(), "hses_file_port": free_udp_port()})
            # The twin's controller runs time_scale x faster than the host clock the poller samples on:
            # poll faster so that a segment still gets several joint states (docs/twin.md).
            data["controller"]["state_poll_hz"] = min(800.0, max(base.controller.state_poll_hz,
                                                                 25.0 * opts.time_scale))
        if base.camera.source.kind == "genicam":
            # The twin's GigE Vision camera answers on 127.0.0.1 (by IP: opening by device id would
            # broadcast discovery); it streams only while a job runs (the controller's clock stands still
            # between jobs), so a long frame wait is not a lost camera here -- the stream watch is.
            # The camera is the twin's, started after the daemon: the daemon's first open waits for it.
            # Its frames come time_scale x faster than a real camera's: as many more stream buffers give the
            # daemon the same slack in frame periods as on a cell (8 buffers at 30 fps: 267 ms).
            n_buffers = int(min(1024, max(base.camera.source.n_buffers,
                                          math.ceil(base.camera.source.n_buffers * opts.time_scale))))
            # The loopback is a jumbo link (MTU 65536): 8192-byte packets, as on a camera NIC with jumbo frames,
            # are 19 datagrams a frame instead of 110, which a receive thread starved on a loaded host loses
            # far less often (docs/benchmarks.md, GenICam frame path).
            packet = base.camera.source.packet_size or 8192
            data["camera"]["source"].update({"uri": "127.0.0.1", "timeout_s": 30.0, "open_timeout_s": 30.0,
                                             "n_buffers": n_buffers, "packet_size": packet})
        data["urdf"] = str(repo_path(base.urdf))
        # The live view shows the camera at its own pace in wall time, as on a cell (30 frames a second), not
        # time_scale x faster: no screen shows 3,000 frames a second, and each costs the supervisor a
        # 153.6 kB copy. The recording keeps its frames in controller time (record_frame_every) as ever.
        live = data["live"]
        live["frame_every"] = min(1000, int(live["frame_every"]) * max(1, round(opts.time_scale)))
        if opts.live is not None:
            # the daemon republishes only the frames this build keeps (through the router and the supervisor's
            # Python): the gcd of the live view's and the recording's keep-every-N
            live["preview_every"] = opts.live.preview_every(schema.from_mapping(LiveConfig, live, "<twin live>"))
        run.mkdir(parents=True, exist_ok=True)
        # The twin's true camera chain: drawn once per build folder (a resumed build keeps its camera).
        from arcloop.twin.camera_truth import TRUTH_FILE, truth_for_build

        truth = truth_for_build(run, base.camera, opts.seed, opts.camera_errors,
                                frame_drop_fraction=opts.frame_drop_fraction,
                                camera_time_offset_s=opts.camera_time_offset_s)
        if opts.daemon_camera == "true":
            data["camera"] = truth.camera_section(data["camera"])
        daemon_cfg = run / "daemon_cell.yaml"
        atomic_write_bytes(daemon_cfg, yaml.safe_dump(data, sort_keys=False).encode(), mode=0o600)
        client = dict(data, zenoh={"mode": "peer", "connect": [endpoint], "listen": [],
                                   "multicast_scouting": False, "retry_max_ms": 1000, "tls": tls})
        # The stream watch counts wall time; the twin's controller runs up to time_scale x faster, so its
        # timeout shrinks with it (at least 0.5 s of wall time: host jitter must not read as a lost stream).
        safety = dict(client.get("safety", {}))
        safety["stream_timeout_s"] = max(0.5, float(base.safety.stream_timeout_s) / max(1.0, opts.time_scale))
        client["safety"] = safety
        self.config = schema.from_mapping(CellConfig, client, "<twin cell>")
        self.session = open_session(self.config, identity="supervisor")
        genicam = self._genicam = base.camera.source.kind == "genicam"
        if genicam:   # one twin GigE Vision camera per address (GVCP's port is fixed): taken for the build
            from arcloop.twin.gv_feed import GvcpLock

            self._gvcp_lock = GvcpLock("127.0.0.1").acquire()
        self.daemon_proc = DaemonProcess(daemon_cfg, self.config.cell, self.session,
                                         stderr_path=run / "arcloopd.log",
                                         ready_timeout_s=20.0 + (30.0 if genicam else 0.0))
        self.daemon_proc.launch()
        if not genicam:
            self.daemon_proc.wait_ready()
        else:   # the daemon waits for the twin's camera: the twin starts once the daemon's router listens
            self._wait_listening(port, 20.0)
        cmd = [sys.executable, "-m", "arcloop", "twin", "--log-level", "warning", "--config", str(daemon_cfg), "run",
               "--plan", str(plan_path), "--connect", endpoint, "--state-to", f"127.0.0.1:{udp}",
               "--time-scale", str(opts.time_scale), "--dwell-speedup", str(opts.dwell_speedup),
               "--fps", str(opts.fps), "--seed", str(opts.seed),
               "--renderer", opts.renderer, "--camera-truth", str(run / TRUTH_FILE)]
        # Each fault fires once per build folder: the twin records what fired, a resumed twin skips it.
        fired_file = run / "twin_faults_fired.json"
        for f in pending_faults(opts.faults, fired_file):
            cmd += ["--fault", f]
        cmd += ["--fault-record", str(fired_file)]
        if hses:
            cmd += ["--hses-port", str(data["controller"]["hses_port"]),
                    "--hses-file-port", str(data["controller"]["hses_file_port"])]
        if part_state is not None:
            state_file = run / "twin_state_restore.npz"
            atomic_write_bytes(state_file, part_state)
            cmd += ["--state", str(state_file)]
        self._twin_log = open(run / "twin.log", "a")
        self.twin_proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                          stderr=self._twin_log, text=True, preexec_fn=die_with_parent,
                                          start_new_session=True)
        line = self.twin_proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the twin cell did not start (see {run / 'twin.log'})")
        ready = json.loads(line)
        if genicam:
            self.daemon_proc.wait_ready()
        if hses:   # the stock cell's interfaces: commands, state and jobs over HSES
            from arcloop.dx200.hses_client import HsesClient

            self.client = HsesClient("127.0.0.1", ready["hses_port"], ready["hses_file_port"], timeout_s=2.0)
        else:
            self.client = Dx200Client(host="127.0.0.1", command_port=ready["command_port"],
                                      ftp_port=ready["ftp_port"], ftp_user=self.config.controller.ftp_user,
                                      ftp_password=self.config.controller.ftp_password, timeout_s=10.0)
        self.client.connect()
        self.limits = with_cell_limits(self.client, self.config)
        self.controller = ControllerLink(self.client, self.config.safety.poll_s)
        self.twin = TwinLink(self.session, Keys(self.config.cell))

    def _wait_listening(self, port: int, timeout_s: float) -> None:
        """Until the daemon's Zenoh router accepts TCP on 127.0.0.1:``port`` (DaemonError if it exits
        or does not within ``timeout_s``)."""
        import socket

        assert self.daemon_proc is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.daemon_proc.alive():
                self.daemon_proc.wait_ready()   # raises with the daemon's stderr
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                return
            except OSError:
                time.sleep(0.05)
        raise DaemonError(f"arcloopd did not listen on tcp/127.0.0.1:{port} within {timeout_s:.0f} s "
                          f"(its log: {self.daemon_proc.stderr_path})")

    def close(self) -> None:
        """Stops what was started, in reverse order; safe to call twice and after a failed start."""
        try:
            if self.client is not None:
                self.client.close()
        except Exception:
            pass
        self.client = None
        if self._genicam and self.daemon_proc is not None:
            # The daemon first, while its camera still answers: Aravis releases a GigE Vision camera by
            # a GVCP write, which against a camera already gone retries for seconds.
            self.daemon_proc.stop()
        if self.twin_proc is not None and self.twin_proc.poll() is None:
            self.twin_proc.terminate()
            try:
                self.twin_proc.wait(10)
            except subprocess.TimeoutExpired:
                self.twin_proc.kill()
        if self._twin_log is not None:
            self._twin_log.close()
            self._twin_log = None
        if self.daemon_proc is not None:
            self.daemon_proc.stop()
        if self.session is not None:
            self.session.close()
            self.session = None
        if self._gvcp_lock is not None:
            self._gvcp_lock.release()
            self._gvcp_lock = None


def pending_faults(faults: list[str], fired_file: Path) -> list[str]:
    """The faults (KIND@LAYER) of ``faults`` not yet in the twin's record of fired faults."""
    fired: set[str] = set()
    if fired_file.is_file():
        fired = {f"{r['kind']}@{int(r['layer'])}" for r in json.loads(fired_file.read_text() or "[]")}
    return [f for f in faults if f not in fired]


def open_cell(cell: str, run_dir: Path, plan_path: Path, part_state: bytes | None, twin: TwinOptions) -> Cell:
    """``cell`` = "twin" starts the twin; anything else is a cell YAML to join."""
    if cell == "twin":
        return LoopbackTwin.start(run_dir, plan_path, part_state, twin)
    return RealCell.join(cell)
