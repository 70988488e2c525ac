"""The cell config (``config/cell.yaml``): one schema for the supervisor and the daemon.

The daemon loads its config through this module too (in its embedded interpreter), so
both sides validate the same file the same way. See README "Config" for every key
(``arcloop config schema`` prints them).
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

from arcloop.config import schema
from arcloop.config.schema import ConfigError, field

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")


@dataclass
class TlsConfig:
    """The mutual-TLS keys of this process on the cell's Zenoh network (``arcloop cell keys --out DIR``
    makes them; docs/reliability.md). ``{identity}`` in a path is replaced by the process's identity
    (daemon, supervisor, twin, viewer), so one cell YAML serves every process. Relative paths are
    relative to the cell YAML's folder."""

    ca_certificate: str = field("", doc="The cell CA's certificate (PEM): a peer is admitted only with a "
                                "certificate it signed.")
    certificate: str = field("", doc="This process's certificate (PEM); its common name is its identity "
                             "in the access control, e.g. keys/{identity}.pem.")
    private_key: str = field("", doc="This process's private key (PEM, file mode 0600), e.g. "
                             "keys/{identity}.key.")

    def paths(self) -> dict[str, str]:
        return {"ca_certificate": self.ca_certificate, "certificate": self.certificate,
                "private_key": self.private_key}


@dataclass
class ZenohConfig:
    mode: str = field("peer", doc="Zenoh session mode.", choices=("peer", "client", "router"))
    listen: list[str] = field(default_factory=list, doc="Endpoints to listen on, e.g. tcp/127.0.0.1:7447.")
    connect: list[str] = field(default_factory=list, doc="Endpoints to connect to (a router or a peer).")
    multicast_scouting: bool = field(False, doc="UDP multicast discovery; off for tests and isolated cells.")
    retry_max_ms: int = field(1000, doc="Longest wait between attempts to (re)connect a connect endpoint (ms); "
                              "the first retry is after 50 ms.", min=50)
    tls: TlsConfig = field(default_factory=TlsConfig, doc="Mutual-TLS keys for tls/ endpoints (required with "
                           "them).")
    allow_plain: bool = field(False, doc="Allow unencrypted, unauthenticated endpoints (tcp/, udp/, ...): "
                              "anyone who reaches them may publish heights and arm layers. For isolated "
                              "tests only; a cell uses tls/ endpoints.")

    def uses_tls(self) -> bool:
        return any(ep.startswith("tls/") for ep in self.listen + self.connect)

    def validate(self) -> None:
        for name in ("listen", "connect"):
            for i, ep in enumerate(getattr(self, name)):
                if not _ENDPOINT.match(ep):
                    raise ConfigError(f"{name}[{i}]: expected an endpoint like tls/HOST:PORT, got {ep!r}")
                if not ep.startswith("tls/") and not self.allow_plain:
                    raise ConfigError(f"{name}[{i}]: expected a tls/HOST:PORT endpoint (mutual TLS), got {ep!r} "
                                      f"(allow_plain: true allows an unauthenticated cell)")
        if self.uses_tls():
            for key, value in self.tls.paths().items():
                if not value:
                    raise ConfigError(f"tls.{key}: required with tls/ endpoints (arcloop cell keys --out DIR "
                                      f"makes the files)")
        if self.mode == "client" and not self.connect:
            raise ConfigError("connect: a client session needs at least one endpoint to connect to")


@dataclass
class ControllerConfig:
    kind: str = field("twin", doc="twin: the emulator started by the supervisor; dx200: a real controller.",
                      choices=("twin", "dx200"))
    host: str = field("127.0.0.1", doc="Controller address (FTP and port-80 commands).")
    command_port: int = field(80, doc="TCP port of the remote command server (HOSTCTRL_REQUEST).", min=0, max=65535)
    ftp_port: int = field(21, doc="FTP port for job upload.", min=0, max=65535)
    ftp_user: str = field("ftp", doc="FTP user.")
    ftp_password: str = field("", doc="FTP password.")
    state_host: str = field("127.0.0.1", doc="Address the daemon binds to receive the UDP state stream.")
    state_port: int = field(11000, doc="UDP port of the state stream (MotoPlus app sends here).", min=0, max=65535)
    timeout_s: float = field(5.0, doc="Timeout of one controller request (s).", min=0.01)
    tool: int = field(0, doc="Tool number (///TOOL) every job is written with: the torch's tool file on the "
                      "controller.", min=0, max=63)
    protocol: str = field("ethernet", doc="How arcloop talks to the controller: ethernet (the port-80 Ethernet "
                          "server for commands, FTP for jobs, a MotoPlus application's UDP state stream for the "
                          "joints) or hses (the High Speed Ethernet Server, a standard DX200 function: UDP "
                          "hses_port for commands and positions, hses_file_port for jobs).",
                          choices=("ethernet", "hses"))
    hses_port: int = field(10040, doc="UDP port of the HSES robot control server.", min=0, max=65535)
    hses_file_port: int = field(10041, doc="UDP port of the HSES file control server.", min=0, max=65535)
    state_poll_hz: float = field(200.0, doc="protocol hses: how often the daemon polls the positions of RB1, RB2 "
                                 "and ST1 (Hz).", min=1.0, max=2000.0)


# The lab's OpenCV calibration of the FLIR A320 (docs/process.md, camera), and the hand-eye of the
# camera on the MA1440 flange (same as the URDF's camera link, urdf/cell.urdf).
_A320_DISTORTION = [-0.666, 21.50, 0.0124, 4.6e-5, -284.7]
_HAND_EYE_R = [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]


@dataclass
class FrameSourceConfig:
    kind: str = field("twin", doc="Where frames come from: twin (the digital twin's stream over Zenoh), files "
                      "(a directory of PNG/TIFF frames), device (OpenCV VideoCapture index or path), gstreamer "
                      "(an OpenCV GStreamer pipeline), genicam (a GigE Vision camera through Aravis, e.g. the "
                      "FLIR A320).", choices=("twin", "files", "device", "gstreamer", "genicam"))
    uri: str = field("", doc="files: directory or glob; device: index (e.g. '0') or /dev/videoN; gstreamer: "
                     "the pipeline string; genicam: the camera's device id or IP address; twin: unused.")
    pixel_format: str = field("Mono16", doc="genicam: the pixel format asked of the camera (Mono16: raw counts; "
                              "Mono8 accepted).", choices=("Mono16", "Mono8"))
    roi: list[int] = field(default_factory=list, doc="genicam: region of interest [x, y, width, height] (px); "
                           "[]: the full sensor.")
    packet_size: int = field(0, doc="genicam: GigE Vision stream packet size (bytes); 0: negotiated.", min=0,
                             max=16384)
    timeout_s: float = field(1.0, doc="genicam: wait this long for a frame before counting a gap and reconnecting "
                             "(s).", min=0.01, max=60.0)
    n_buffers: int = field(8, doc="genicam: frame buffers the daemon gives the camera's stream (and its socket "
                           "buffer, up to net.core.rmem_max): how many frame periods the daemon may be late "
                           "before frames are lost.", min=2, max=1024)
    stream_nice: int = field(-10, doc="genicam: nice level of the thread that receives the camera's packets "
                             "(-20..19, 0: the process's); raising it needs CAP_SYS_NICE, else it is reported and "
                             "left.", min=-20, max=19)
    open_timeout_s: float = field(10.0, doc="genicam: at start the daemon retries opening the camera this long "
                                  "before it gives up (s; a camera still booting after power-on).", min=0.0,
                                  max=600.0)
    fps: float = field(30.0, doc="Nominal frame rate (Hz); files are replayed at this rate.", min=0.1, max=1000.0)
    idle_fps: float = field(0.0, doc="twin: the frame rate the daemon asks of the camera while no layer is armed "
                            "(interpass waits, moves between layers: only the interpass rule's IR reading needs a "
                            "frame then), fps again when it arms one (Hz; 0: always fps). At most fps, and a frame "
                            "at least twice within safety.stream_timeout_s.", min=0.0, max=1000.0)
    bit_depth: int = field(16, doc="16: raw counts (the A320's radiometric stream); 8: display-scaled grey.",
                           choices=(8, 16))
    rotation_deg: int = field(0, doc="Clockwise rotation the source applies to the sensor image; frames are "
                              "rotated back before tracking (the lab's recorded frames: 90).",
                              choices=(0, 90, 180, 270))
    timestamp_offset_s: float = field(0.0, doc="Added to each frame's arrival time to get its exposure time on "
                                      "the joint-state clock (s); calibrate for the camera's latency.",
                                      min=-1.0, max=1.0)

    def validate(self) -> None:
        if self.roi and (len(self.roi) != 4 or self.roi[2] <= 0 or self.roi[3] <= 0 or min(self.roi) < 0):
            raise ConfigError(f"roi: expected [x, y, width, height] with width, height > 0, got {self.roi}")
        if self.kind == "genicam" and not self.uri:
            raise ConfigError("uri: a genicam source needs the camera's device id or IP address")
        if self.idle_fps > 0 and self.kind != "twin":
            # GenICam could (AcquisitionFrameRate), but its gap timeout (timeout_s) and reconnects would
            # have to follow the rate: not built (docs/twin.md)
            raise ConfigError(f"idle_fps: only a twin source follows the daemon's rate, not {self.kind}; use 0")
        if self.idle_fps > self.fps:
            raise ConfigError(f"idle_fps: expected at most fps ({self.fps:g}), got {self.idle_fps:g}")


@dataclass
class CameraConfig:
    width: int = field(320, doc="Sensor width (px, native orientation).", min=1, max=4096)
    height: int = field(240, doc="Sensor height (px, native orientation).", min=1, max=4096)
    fx: float = field(749.40, doc="Focal length along u (px).", min=1e-6)
    fy: float = field(751.47, doc="Focal length along v (px).", min=1e-6)
    cx: float = field(159.93, doc="Principal point u (px; pixel centres at integers).")
    cy: float = field(146.52, doc="Principal point v (px).")
    distortion: list[float] = field(default_factory=lambda: list(_A320_DISTORTION),
                                    doc="OpenCV distortion [k1, k2, p1, p2, k3]; all zero = ideal pinhole.")
    hand_eye_rotation: list[list[float]] = field(default_factory=lambda: [list(r) for r in _HAND_EYE_R],
                                                 doc="R_FC: camera axes (columns x_C, y_C, z_C) in the MA1440 "
                                                 "flange frame, 3x3 row-major; orthonormal, det +1.")
    hand_eye_translation_mm: list[float] = field(default_factory=lambda: [0.0, 0.0, 80.0],
                                                 doc="p_FC: camera optical centre in the MA1440 flange frame (mm).")
    source: FrameSourceConfig = field(default_factory=FrameSourceConfig, doc="The frame source.")

    def validate(self) -> None:
        if len(self.distortion) != 5:
            raise ConfigError(f"distortion: expected 5 values [k1, k2, p1, p2, k3], got {len(self.distortion)}")
        if len(self.hand_eye_translation_mm) != 3:
            raise ConfigError(f"hand_eye_translation_mm: expected 3 values, got {len(self.hand_eye_translation_mm)}")
        R = self.hand_eye_rotation
        if len(R) != 3 or any(len(row) != 3 for row in R):
            raise ConfigError("hand_eye_rotation: expected a 3x3 matrix (3 rows of 3 numbers)")
        cols = [[R[i][j] for i in range(3)] for j in range(3)]
        for i in range(3):
            for j in range(3):
                dot = sum(a * b for a, b in zip(cols[i], cols[j]))
                if abs(dot - (1.0 if i == j else 0.0)) > 1e-6:
                    raise ConfigError("hand_eye_rotation: not orthonormal (columns must be unit and orthogonal)")
        det = (R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) - R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0])
               + R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]))
        if det < 0:
            raise ConfigError("hand_eye_rotation: determinant is -1 (a reflection, not a rotation)")

    def hand_eye_matrix(self) -> list[list[float]]:
        """X_FC as a 4x4 row-major matrix (mm)."""
        R, p = self.hand_eye_rotation, self.hand_eye_translation_mm
        return [list(R[0]) + [p[0]], list(R[1]) + [p[1]], list(R[2]) + [p[2]], [0.0, 0.0, 0.0, 1.0]]


@dataclass
class SafetyConfig:
    """When the supervisor stops the robot (docs/safety.md)."""

    ctwd_nominal_mm: float = field(15.0, doc="Contact-tip-to-work distance the plan holds above the planned "
                                   "surface (mm).", min=0.0)
    ctwd_max_mm: float = field(25.0, doc="Pause before the next layer when the torch would stand further than this "
                               "from the measured surface (the shielding gas no longer covers the weld) (mm).",
                               min=0.0)
    ctwd_min_mm: float = field(5.0, doc="Pause before the next layer when the torch would come closer than this to "
                               "the measured surface (the torch may stub into the part) (mm).", min=0.0)
    stream_timeout_s: float = field(2.0, doc="Stop the robot when no joint state or no camera frame reaches the "
                                    "daemon for this long (wall time) while a job runs (s).", min=0.05)
    poll_s: float = field(0.02, doc="How often the controller is polled (RSTATS, RJSEQ) while a job runs (s).",
                          min=0.005, max=1.0)

    def validate(self) -> None:
        if not (self.ctwd_min_mm < self.ctwd_nominal_mm < self.ctwd_max_mm):
            raise ConfigError(f"ctwd_min_mm < ctwd_nominal_mm < ctwd_max_mm expected, got {self.ctwd_min_mm}, "
                              f"{self.ctwd_nominal_mm}, {self.ctwd_max_mm}")


@dataclass
class LiveConfig:
    """The operator's view of a build (docs/operator.md): a Foxglove WebSocket server and the MCAP recording."""

    enabled: bool = field(True, doc="Serve the build live on host:port (arcloop build --no-live turns it off).")
    host: str = field("127.0.0.1", doc="Address the live server binds to (0.0.0.0: every interface).")
    port: int = field(8765, doc="TCP port of the live server (Foxglove WebSocket); 0: a free port, printed.",
                      min=0, max=65535)
    frame_every: int = field(1, doc="Live view: send every Nth IR camera frame.", min=1, max=1000)
    record_frame_every: int = field(30, doc="Recording DIR/build.mcap: keep every Nth IR camera frame (30: one a "
                                    "second at 30 fps, about 80 kB each); 0: no frames.",
                                    min=0, max=100000)
    preview_every: int = field(3, doc="camera.source.kind twin: the daemon republishes every Nth camera frame it "
                               "takes on camera/preview, which the live view and the recording read (so the "
                               "supervisor does not receive every 153.6 kB frame to keep a few; frame_every and "
                               "record_frame_every still count camera frames, rounded to previews); 0: they "
                               "read camera/frame, every frame. A twin build (arcloop build --cell twin) raises it "
                               "to what it keeps: with no live view, record_frame_every.", min=0, max=1000)

    def preview_every_for(self, live_view: bool, record: bool) -> int:
        """The daemon's preview decimation for a supervisor that keeps the live view's frames (``live_view``)
        and the recording's (``record``): the largest that still holds every frame they keep (the gcd of
        their keep-every-Ns), never below ``preview_every``; ``preview_every`` itself when it is 0 or nothing
        keeps frames."""
        import math

        needs = ([self.frame_every] if live_view else []) + ([self.record_frame_every] if record and
                                                              self.record_frame_every > 0 else [])
        if self.preview_every == 0 or not needs:
            return self.preview_every
        g = math.gcd(*needs)
        return g if g >= self.preview_every else self.preview_every

    def every(self, frames: int) -> int:
        """A keep-every-N of camera frames as a keep-every-N of the frames the supervisor receives (the
        previews, or every frame without them); 0 stays 0."""
        return 0 if frames == 0 else max(1, round(frames / max(1, self.preview_every)))


@dataclass
class CellConfig:
    cell: str = field("twin", doc="Cell name: the <cell> in every Zenoh key arcloop/<cell>/...")
    zenoh: ZenohConfig = field(default_factory=ZenohConfig, doc="Zenoh session.")
    controller: ControllerConfig = field(default_factory=ControllerConfig, doc="The DX200 controller.")
    urdf: str = field("urdf/cell.urdf", doc="The cell URDF (relative to the repository or absolute).")
    camera: CameraConfig = field(default_factory=CameraConfig, doc="The IR camera: intrinsics, distortion, "
                                 "hand-eye on the MA1440 flange, frame source.")
    safety: SafetyConfig = field(default_factory=SafetyConfig, doc="Stand-off limits and stream watch: when the "
                                 "supervisor stops the robot.")
    live: LiveConfig = field(default_factory=LiveConfig, doc="Live view (Foxglove WebSocket) and recording (MCAP).")

    def validate(self) -> None:
        from arcloop import core  # the key builder owns the rule: a cell name is one key chunk

        try:
            core.Keys(self.cell)
        except ValueError:
            raise ConfigError(f"cell: expected letters, digits, '_' or '-', got {self.cell!r}") from None


def load_cell_config(path: str | Path, override: dict | None = None) -> CellConfig:
    """Loads and validates a cell config; raises ConfigError naming the file and key. Relative key
    paths (zenoh.tls) are made absolute against the file's folder."""
    cfg = schema.load(CellConfig, path, override)
    idle, timeout = cfg.camera.source.idle_fps, cfg.safety.stream_timeout_s
    if idle > 0 and 2.0 / idle > timeout:
        # The stream watch would take a camera at the idle rate for a lost one during a job between
        # layers. (Checked on the file, in controller time = wall time; a twin's derived config scales
        # the watch's timeout to its time scale, and its frames come as much faster.)
        raise ConfigError(f"{path}: camera.source.idle_fps: {idle:g} Hz gives a frame every {1 / idle:g} s, but "
                          f"safety.stream_timeout_s {timeout:g} s needs at least two frames within it "
                          f"(>= {2 / timeout:g} Hz)")
    tls, folder = cfg.zenoh.tls, Path(path).absolute().parent
    for key, value in tls.paths().items():
        if value and not Path(value).is_absolute():
            setattr(tls, key, os.path.normpath(folder / value))
    return cfg


def cell_config_json(path: str) -> str:
    """The resolved config as JSON with its digest: what the daemon reads (one schema)."""
    cfg = load_cell_config(path)
    data = schema.to_dict(cfg)
    data["_digest"] = schema.digest(cfg)
    data["_source"] = str(Path(path).resolve())
    from arcloop.util.paths import repo_path

    data["_urdf"] = str(repo_path(cfg.urdf))
    from arcloop.bus.session import zenoh_config_dict

    # The daemon opens its session from this (arcloop.bus.session builds every session's Zenoh config).
    data["_zenoh_config"] = zenoh_config_dict(cfg.zenoh, cfg.cell, "daemon")
    return json.dumps(data)
