"""The build as Foxglove messages: one :class:`FoxglovePublisher` per foxglove-sdk context (the live
server's, the MCAP recording's), implementing :class:`arcloop.live.observer.BuildObserver`.

Topics (``TOPICS``; the saved layout config/foxglove/arcloop_layout.json shows them):

    /arcloop/ir/image        foxglove.RawImage, mono16 raw counts (the frames it is given: decimated before)
    /arcloop/ir/annotations  foxglove.ImageAnnotations: the tracked flame (circle), its layer/segment/height
    /arcloop/scene           foxglove.SceneUpdate in frame "part" (m): the part as built, one ring per layer
                             coloured by height error (blue low, red high, grey missing); torch and camera
    /arcloop/layer           JSON arcloop.Layer: per segment desired/measured height, error, speed, target
    /arcloop/flame           JSON arcloop.Flame: each flame observation (layer, segment, height, quality)
    /arcloop/robot/state     JSON: the daemon's robot/state, at most 10 per second
    /arcloop/status          JSON arcloop.BuildStatus: layer, RMS, ETA, outcome
    /arcloop/events          foxglove.Log: the build store's events (pause, stop, calibration, ...)

Runs on its own worker thread (arcloop.live.observer.Queued): nothing here is on the build's path.
"""
from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np

from arcloop.live.observer import BuildInfo, LayerView

TOPICS = {"image": "/arcloop/ir/image", "annotations": "/arcloop/ir/annotations", "scene": "/arcloop/scene",
          "layer": "/arcloop/layer", "flame": "/arcloop/flame", "robot": "/arcloop/robot/state",
          "status": "/arcloop/status", "events": "/arcloop/events"}
SCENE_FRAME = "part"
_MM = 1e-3   # Foxglove's 3D panel is in metres
#: event kinds shown as warnings / errors in the Log panel
_WARN = {"solver_fallback", "heights_missing", "heights_lost", "standoff", "layer_aborted", "reweld", "stop"}
_ERROR = {"pause", "controller_stop"}


def _json_schema(name: str, props: dict[str, Any]) -> Any:
    import foxglove

    return foxglove.Schema(name=name, encoding="jsonschema",
                           data=json.dumps({"type": "object", "title": name, "properties": props}).encode())


_NUM_ARRAY = {"type": "array", "items": {"type": ["number", "null"]}}
LAYER_SCHEMA = ("arcloop.Layer", {
    "layer": {"type": "integer"}, "direction": {"type": "integer"}, "segment": {"type": "array"},
    "desired_height_mm": _NUM_ARRAY, "measured_height_mm": _NUM_ARRAY, "error_mm": _NUM_ARRAY,
    "speed_mm_s": _NUM_ARRAY, "target_increment_mm": _NUM_ARRAY, "reading_count": _NUM_ARRAY,
    "spread_mm": _NUM_ARRAY, "rmse_mm": {"type": ["number", "null"]}, "missing_segments": {"type": "integer"}})
FLAME_SCHEMA = ("arcloop.Flame", {
    "t": {"type": "number"}, "frame": {"type": "integer"}, "layer": {"type": "integer"},
    "status": {"type": "integer"}, "u": {"type": "number"}, "v": {"type": "number"},
    "height_mm": {"type": "number"}, "segment": {"type": "integer"}, "quality_mm": {"type": "number"}})
STATUS_SCHEMA = ("arcloop.BuildStatus", {
    "state": {"type": "string"}, "layer": {"type": "integer"}, "planned_layers": {"type": "integer"},
    "rmse_mm": {"type": ["number", "null"]}, "eta_s": {"type": "number"}, "mode": {"type": "string"}})
ROBOT_SCHEMA = ("arcloop.RobotState", {
    "job_line": {"type": "integer"}, "running": {"type": "boolean"}, "robot1_rad": _NUM_ARRAY,
    "robot2_rad": _NUM_ARRAY, "station_rad": _NUM_ARRAY})


def _clean(a: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(x) else float(x) for x in np.asarray(a, float)]


def error_colour(e: float, scale: float) -> tuple[float, float, float]:
    """Blue (too low) - white (on target) - red (too high), full colour at +-scale; NaN: grey."""
    if not math.isfinite(e):
        return (0.55, 0.55, 0.55)
    x = max(-1.0, min(1.0, e / scale))
    return (1.0, 1.0 - x, 1.0 - x) if x >= 0 else (1.0 + x, 1.0 + x, 1.0)


def quat_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method: stable for every rotation)."""
    m = np.asarray(R, float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    i = int(np.argmax([m[0, 0], m[1, 1], m[2, 2]]))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k]) * 2
    q = [0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (m[j, i] + m[i, j]) / s
    q[k] = (m[k, i] + m[i, k]) / s
    return (q[0], q[1], q[2], (m[k, j] - m[j, k]) / s)


#: rotates the x axis onto z: a Foxglove arrow (drawn along its x) along a frame's z axis
_X_TO_Z = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


class FoxglovePublisher:
    """Converts the build's hooks into Foxglove messages on ``context``'s channels."""

    def __init__(self, context: Any, robot_hz: float = 10.0, torch_hz: float = 10.0) -> None:
        import foxglove
        from foxglove.channels import ImageAnnotationsChannel, LogChannel, RawImageChannel, SceneUpdateChannel

        self._robot_dt = 1.0 / robot_hz
        self._torch_dt = 1.0 / torch_hz
        self.ch_image = RawImageChannel(TOPICS["image"], context=context)
        self.ch_ann = ImageAnnotationsChannel(TOPICS["annotations"], context=context)
        self.ch_scene = SceneUpdateChannel(TOPICS["scene"], context=context)
        self.ch_events = LogChannel(TOPICS["events"], context=context)
        json_ch = lambda key, sch: foxglove.Channel(TOPICS[key], schema=_json_schema(*sch),  # noqa: E731
                                                    message_encoding="json", context=context)
        self.ch_layer = json_ch("layer", LAYER_SCHEMA)
        self.ch_flame = json_ch("flame", FLAME_SCHEMA)
        self.ch_status = json_ch("status", STATUS_SCHEMA)
        self.ch_robot = json_ch("robot", ROBOT_SCHEMA)
        self.info: BuildInfo | None = None
        self.layers: dict[int, LayerView] = {}
        #: each layer's ring of the part scene, made once per layer view (layer -> (view, LinePrimitive))
        self._part_lines: dict[int, tuple[LayerView, Any]] = {}
        self.frames_sent = 0
        self._image_stamp: dict[int, int] = {}    # frame index -> the stamp its image was sent with
        self._last_robot = 0.0
        self._last_torch = 0.0
        self._status: dict[str, Any] = {"state": "starting"}

    # ---- helpers -------------------------------------------------------------------------
    @staticmethod
    def _stamp(ns: int) -> Any:
        from foxglove.messages import Timestamp

        return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)

    def _json(self, ch: Any, msg: dict[str, Any], ns: int) -> None:
        ch.log(json.dumps(msg, allow_nan=False).encode(), log_time=ns)

    # ---- hooks ---------------------------------------------------------------------------
    def build_started(self, info: BuildInfo) -> None:
        self.info = info
        self._status = {"state": "running", "part": info.part, "mode": info.mode,
                        "planned_layers": info.planned_layers, "layer": -1, "out": info.out}
        self._json(self.ch_status, self._status, time.time_ns())

    def frame(self, header: Any, pixels: np.ndarray) -> None:
        from foxglove.messages import RawImage

        ns = time.time_ns()
        px = np.ascontiguousarray(pixels)
        enc = "mono16" if px.dtype == np.uint16 else "mono8"
        if px.dtype == np.uint16 and px.dtype.byteorder == ">":
            px = px.byteswap()
        self.ch_image.log(RawImage(timestamp=self._stamp(ns), frame_id="ir_camera", width=int(px.shape[1]),
                                   height=int(px.shape[0]), encoding=enc, step=int(px.strides[0]),
                                   data=px.tobytes()), log_time=ns)
        self.frames_sent += 1
        self._image_stamp[int(header.frame_index)] = ns
        if len(self._image_stamp) > 256:
            for k in sorted(self._image_stamp)[:128]:
                del self._image_stamp[k]

    def flame(self, obs: dict[str, Any]) -> None:
        ns = time.time_ns()
        self._json(self.ch_flame, {k: obs[k] for k in FLAME_SCHEMA[1] if k in obs and obs[k] is not None}, ns)
        status = int(obs.get("status", 0))
        img_ns = self._image_stamp.get(int(obs.get("frame", -1)))
        if status >= 1 and "u" in obs and img_ns is not None:
            self._annotate(obs, img_ns)
        if status >= 2 and obs.get("segment") is not None and ns * 1e-9 - self._last_torch >= self._torch_dt:
            self._last_torch = ns * 1e-9
            self._torch(int(obs.get("layer", -1)), int(obs["segment"]), ns)

    def _annotate(self, obs: dict[str, Any], ns: int) -> None:
        from foxglove.messages import (CircleAnnotation, Color, ImageAnnotations, Point2, TextAnnotation)

        u, v = float(obs["u"]), float(obs["v"])
        yellow = Color(r=1.0, g=0.85, b=0.0, a=1.0)
        text = f"layer {obs.get('layer')}"
        if obs.get("segment") is not None:
            text += f"  segment {obs['segment']}"
        if obs.get("height_mm") is not None:
            text += f"  h {float(obs['height_mm']):.2f} mm"
        area = float(obs.get("area") or 16.0)
        msg = ImageAnnotations(
            circles=[CircleAnnotation(timestamp=self._stamp(ns), position=Point2(x=u, y=v),
                                      diameter=max(8.0, 2.0 * math.sqrt(area / math.pi) + 6.0), thickness=2.0,
                                      outline_color=yellow, fill_color=Color(r=0, g=0, b=0, a=0))],
            texts=[TextAnnotation(timestamp=self._stamp(ns), position=Point2(x=4.0, y=14.0), text=text,
                                  font_size=12.0, text_color=yellow,
                                  background_color=Color(r=0, g=0, b=0, a=0.6))])
        self.ch_ann.log(msg, log_time=ns)

    def _torch(self, layer: int, segment: int, ns: int) -> None:
        from foxglove.messages import (ArrowPrimitive, Color, Pose, Quaternion, SceneEntity, SceneUpdate, Vector3)

        info = self.info
        if info is None or info.X_PT is None or not (0 <= layer < info.X_PT.shape[0]) \
                or not (0 <= segment < info.X_PT.shape[1]):
            return

        def arrow(X: np.ndarray, length_mm: float, colour: Color) -> ArrowPrimitive:
            R = np.asarray(X[:3, :3], float)
            tail = np.asarray(X[:3, 3], float) - length_mm * R[:, 2]   # the head ends on the frame's origin
            q = quat_from_matrix(R @ _X_TO_Z)
            return ArrowPrimitive(pose=Pose(position=Vector3(x=tail[0] * _MM, y=tail[1] * _MM, z=tail[2] * _MM),
                                            orientation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])),
                                  shaft_length=0.8 * length_mm * _MM, shaft_diameter=4 * _MM,
                                  head_length=0.2 * length_mm * _MM, head_diameter=9 * _MM, color=colour)
        entities = [SceneEntity(timestamp=self._stamp(ns), frame_id=SCENE_FRAME, id="torch",
                                arrows=[arrow(info.X_PT[layer, segment], 60.0, Color(r=1.0, g=0.6, b=0.0, a=1.0))])]
        if info.X_PC is not None and 0 <= layer < info.X_PC.shape[0]:
            entities.append(SceneEntity(timestamp=self._stamp(ns), frame_id=SCENE_FRAME, id="camera",
                                        arrows=[arrow(info.X_PC[layer], 80.0, Color(r=0.2, g=0.8, b=1.0, a=1.0))]))
        self.ch_scene.log(SceneUpdate(entities=entities), log_time=ns)

    def robot_state(self, state: dict[str, Any]) -> None:
        ns = time.time_ns()
        if ns * 1e-9 - self._last_robot < self._robot_dt:
            return
        self._last_robot = ns * 1e-9
        self._json(self.ch_robot, {k: state[k] for k in ("job_line", "running", "robot1_rad", "robot2_rad",
                                                          "station_rad", "t_host_s") if k in state}, ns)

    def layer_done(self, view: LayerView) -> None:
        ns = time.time_ns()
        self.layers[view.layer] = view
        self._json(self.ch_layer, {
            "layer": view.layer, "direction": view.direction, "segment": list(range(len(view.h_d))),
            "desired_height_mm": _clean(view.h_d), "measured_height_mm": _clean(view.h), "error_mm": _clean(view.e),
            "speed_mm_s": _clean(view.v), "target_increment_mm": _clean(view.dh_target),
            "reading_count": [int(c) for c in view.count], "spread_mm": _clean(view.spread),
            "rmse_mm": view.rmse_mm, "missing_segments": view.missing}, ns)
        self._scene_part(ns)

    def _scene_part(self, ns: int) -> None:
        """The whole part as built so far, one closed ring per layer: a client that joins late sees it all.
        A layer's ring is made once (its view replaced: made again): remaking every ring for every layer
        held the GIL 0.33 ms a ring, 33 ms a layer at layer 100 of the demo, the build thread waiting."""
        from foxglove.messages import SceneEntity, SceneUpdate

        info = self.info
        if info is None:
            return
        lines = []
        for i in sorted(self.layers):
            if i >= info.segment_points_P.shape[0]:
                continue
            view = self.layers[i]
            made = self._part_lines.get(i)
            if made is None or made[0] is not view:
                made = self._part_lines[i] = (view, self._layer_ring(info, i, view))
            lines.append(made[1])
        self.ch_scene.log(SceneUpdate(entities=[SceneEntity(timestamp=self._stamp(ns), frame_id=SCENE_FRAME,
                                                            id="part", lines=lines)]), log_time=ns)

    @staticmethod
    def _layer_ring(info: BuildInfo, i: int, view: LayerView) -> Any:
        """Layer ``i``'s ring: its path points moved by the measured error along the surface normal, coloured by it."""
        from foxglove.messages import Color, LinePrimitive, LinePrimitiveLineType, Point3

        e = np.asarray(view.e, float)
        pts = info.segment_points_P[i] + np.where(np.isfinite(e), e, 0.0)[:, None] * info.segment_normals_P[i]
        cols = [Color(r=c[0], g=c[1], b=c[2], a=1.0) for c in (error_colour(x, info.error_scale_mm) for x in e)]
        return LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=3.0 * _MM, scale_invariant=False,
                             points=[Point3(x=p[0] * _MM, y=p[1] * _MM, z=p[2] * _MM) for p in pts], colors=cols)

    def status(self, status: dict[str, Any]) -> None:
        self._status = {**self._status, **status, "state": "running"}
        self._json(self.ch_status, self._status, time.time_ns())

    def event(self, kind: str, message: str, layer: int | None) -> None:
        from foxglove.messages import Log, LogLevel

        ns = time.time_ns()
        level = LogLevel.Error if kind in _ERROR else LogLevel.Warning if kind in _WARN else LogLevel.Info
        where = f"layer {layer}: " if layer is not None and not message.startswith(f"layer {layer}") else ""
        self.ch_events.log(Log(timestamp=self._stamp(ns), level=level, message=f"{where}{message}", name=kind,
                               file="build.sqlite"), log_time=ns)

    def build_finished(self, outcome: str) -> None:
        self._status = {**self._status, "state": outcome}
        self._json(self.ch_status, self._status, time.time_ns())
