"""The cells a build runs on, behind one interface: the twin (started here) or a real DX200 cell (joined).

A :class:`Cell` gives the build a Zenoh session on the cell, its config, the controller link the
sequencer drives and, for the twin only, the twin link (the part's state and its ground truth).
``LoopbackTwin.start`` starts the daemon and the twin cell process on loopback, on free ports; every
process started here dies with the supervisor (PR_SET_PDEATHSIG), so a killed supervisor never
leaves a twin welding on its own. ``RealCell.join`` points at a real controller and an already
running daemon (cell YAML).
"""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import yaml

from arcloop.bus.keys import Keys
from arcloop.bus.session import open_session
from arcloop.config import schema
from arcloop.config.cell import CellConfig, load_cell_config
from arcloop.daemon.process import DaemonProcess, die_with_parent
from arcloop.loop.sequencer import Paused
from arcloop.util.atomic import write_bytes as atomic_write_bytes
from arcloop.util.netutil import free_tcp_port, free_udp_port
from arcloop.util.paths import CONFIG_DIR, repo_path


@dataclass
class TwinOptions:
    """How the twin runs (ignored on a real cell)."""

    time_scale: float = 20.0     #: upper bound of controller seconds per wall second
    fps: float = 30.0            #: camera frames per controller second
    seed: int = 0                #: random seed of the plant and the camera


class ControllerLink:
    """The sequencer's controller: upload the layer's jobs, start the main one, wait for its end."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def upload(self, files: dict[str, str]) -> None:
        for name, text in files.items():
            self.client.upload_job(name, text, replace=True)

    def run_job(self, name: str, timeout_s: float) -> None:
        c = self.client
        c.svon(True)
        c.start(name)  # the controller is RUNNING when START answers
        c.wait_until(lambda s: not s.running, timeout_s=timeout_s, period_s=0.05)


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

    def standoff_flag(self, layer: int) -> str | None:
        st = self.status()
        ctwd = st["standoff_flags"].get(str(layer))
        if ctwd is None:
            return None
        return (f"layer {layer}: torch-to-work distance {ctwd:.1f} mm is past the stand-off limit "
                f"{st['standoff_limit_mm']:.1f} mm (the weld leaves the shielding gas): stopped")


class Cell(Protocol):
    """What a build needs of a cell, twin or real."""

    config: CellConfig
    session: Any
    controller: ControllerLink
    twin: TwinLink | None

    def close(self) -> None: ...


class RealCell:
    """A real cell: its controller (cell YAML ``controller:``) and a daemon already running on it."""

    def __init__(self, config: CellConfig, session: Any, client: Any) -> None:
        self.config = config
        self.session = session
        self.client = client
        self.controller = ControllerLink(client)
        self.twin: TwinLink | None = None

    @classmethod
    def join(cls, cell_yaml: str | Path) -> "RealCell":
        from arcloop.dx200.client import Dx200Client

        cfg = load_cell_config(cell_yaml)
        session = open_session(cfg)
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
        self.controller: ControllerLink | None = None
        self.twin: TwinLink | None = None
        self.daemon_proc: DaemonProcess | None = None
        self.twin_proc: subprocess.Popen | None = None
        self._twin_log: Any = None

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

        base = load_cell_config(CONFIG_DIR / "cell.yaml")
        port, udp = free_tcp_port(), free_udp_port()
        data = schema.to_dict(base)
        # The daemon is the cell's Zenoh router: the supervisor and the twin are its clients, so
        # everything routes through it (and any other client on the machine can join the cell).
        data["zenoh"] = {"mode": "router", "listen": [f"tcp/127.0.0.1:{port}"], "connect": [],
                         "multicast_scouting": False, "retry_max_ms": 1000}
        data["controller"].update({"kind": "twin", "state_host": "127.0.0.1", "state_port": udp})
        data["urdf"] = str(repo_path(base.urdf))
        run.mkdir(parents=True, exist_ok=True)
        daemon_cfg = run / "daemon_cell.yaml"
        atomic_write_bytes(daemon_cfg, yaml.safe_dump(data, sort_keys=False).encode())
        client = dict(data, zenoh={"mode": "peer", "connect": [f"tcp/127.0.0.1:{port}"], "listen": [],
                                   "multicast_scouting": False, "retry_max_ms": 1000})
        self.config = schema.from_mapping(CellConfig, client, "<twin cell>")
        self.session = open_session(self.config)
        self.daemon_proc = DaemonProcess(daemon_cfg, self.config.cell, self.session,
                                         stderr_path=run / "arcloopd.log")
        self.daemon_proc.start()
        cmd = [sys.executable, "-m", "arcloop", "twin", "--log-level", "warning", "--config", str(daemon_cfg), "run",
               "--plan", str(plan_path), "--connect", f"tcp/127.0.0.1:{port}", "--state-to", f"127.0.0.1:{udp}",
               "--time-scale", str(opts.time_scale), "--fps", str(opts.fps), "--seed", str(opts.seed)]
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
        self.client = Dx200Client(host="127.0.0.1", command_port=ready["command_port"], ftp_port=ready["ftp_port"],
                                  timeout_s=10.0)
        self.client.connect()
        self.controller = ControllerLink(self.client)
        self.twin = TwinLink(self.session, Keys(self.config.cell))

    def close(self) -> None:
        """Stops what was started, in reverse order; safe to call twice and after a failed start."""
        try:
            if self.client is not None:
                self.client.close()
        except Exception:
            pass
        self.client = None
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


def open_cell(cell: str, run_dir: Path, plan_path: Path, part_state: bytes | None, twin: TwinOptions) -> Cell:
    """``cell`` = "twin" starts the twin; anything else is a cell YAML to join."""
    if cell == "twin":
        return LoopbackTwin.start(run_dir, plan_path, part_state, twin)
    return RealCell.join(cell)
