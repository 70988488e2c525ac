"""A planned part as the sequencer sees it: one dict per layer, and the job writer of its layers.

Frames (docs/frames.md): X_SP is the part frame P in the positioner table frame S, fixed for the
whole build; the daemon needs it with the rotation axis to flatten each flame point into a height.
"""
from __future__ import annotations

import dataclasses
import datetime
from typing import Any

import numpy as np

from arcloop.config.process import ProcessConfig
from arcloop.inform.from_plan import camera_job_from_plan, layer_job_from_plan
from arcloop.inform.names import DWELL_KIND, layer_job_name
from arcloop.inform.writer import (JobWriteError, WriterConfig, WrittenJobs, split_refusal, write_dwell_job,
                                   write_layer_job)
from arcloop.loop.sequencer import Paused
from arcloop.loop.store import BuildStore
from arcloop.plan.plan import IK_SOLVED, Plan


class PlanLayers:
    """The sequencer's view of the plan (one dict per layer), with the daemon's geometry."""

    def __init__(self, plan: Plan, store: BuildStore, core: Any, model: Any, layers: int) -> None:
        self.plan = plan
        self.store = store
        self.layers = layers
        X_WS0 = core.forward_kinematics(model, "d500b", np.asarray(plan.q_pos[0, 0], float))
        self.X_SP = np.linalg.inv(X_WS0) @ np.asarray(plan.X_WP[0], float)
        # the part's geometry, the same for every layer (the control law asks for every earlier layer);
        # tuples: each layer's dict shares them, nobody can change them (the daemon gets them as JSON lists)
        self._geometry = {"axis_point_mm": tuple(np.asarray(plan.axis_point_P, float).tolist()),
                          "axis_dir": tuple(np.asarray(plan.axis_dir_P, float).tolist()),
                          "layer_angle_rad": float(plan.layer_angle_rad),
                          "base_thickness_mm": float(plan.base_thickness_mm),
                          "X_SP": tuple(tuple(r) for r in self.X_SP.tolist())}

    def layer(self, i: int) -> dict:
        p = self.plan
        offset = float(self.store.meta("height_offset_mm", 0.0))
        return {"h_d": p.h_d[i], "dh_nom": p.dh_nom[i], "v_nom": p.v_nom[i], "direction": int(p.directions[i]),
                "is_base": bool(p.is_base[i]),
                "geometry": {**self._geometry, "height_offset_mm": offset}}


class PlanJobWriter:
    """Writes and validates one layer's jobs from the plan and the layer's speeds, or pauses.

    Per layer: the weld job ``<PREFIX>_L<nnn>`` (approach, interpass dwell, MOVL down, ARCON with the
    layer's condition -- the base layer's own --, the segments, ARCOF, MOVL up; ``dry_run``: no arc) and,
    when the part has the camera enabled and the plan solved the layer's camera pose, the MA1440's job
    ``<PREFIX>_C<nnn>`` (``WrittenJobs.camera_job``; its file is in ``files``). A layer whose weld job
    would need more lines than one job holds is refused (the daemon maps segments by job line only).
    """

    def __init__(self, plan: Plan, process: ProcessConfig, dry_run: bool = False,
                 config: WriterConfig | None = None) -> None:
        self.plan = plan
        self.process = process
        self.dry_run = dry_run
        self.config = dataclasses.replace(config or WriterConfig(), split=False)
        seq = process.sequence
        if abs(float(plan.approach_height_mm) - seq.approach_height_mm) > 1e-9:
            raise Paused(f"the plan's approach poses are {plan.approach_height_mm:g} mm above the work, the process "
                         f"{process.name} asks for sequence.approach_height_mm = {seq.approach_height_mm:g} mm: "
                         f"plan the part again with this process")

    def dwell_s(self, i: int) -> float:
        """The interpass dwell written before layer ``i`` (none before the first: nothing was welded)."""
        return 0.0 if i == 0 else float(self.process.sequence.interpass.dwell_s)

    def dwell_job(self, i: int, seconds: float) -> WrittenJobs:
        """The interpass wait before layer ``i``'s weld job (``<PREFIX>_W<nnn>``: a TIMER, no motion)."""
        try:
            return write_dwell_job(layer_job_name(self.plan.part_name, i, DWELL_KIND), seconds, config=self.config,
                                   comment=f"interpass wait before layer {i}")
        except JobWriteError as e:
            raise Paused(f"layer {i}: the interpass wait job does not validate, nothing was sent: {e}") from None

    def __call__(self, i: int, pl: dict, v: np.ndarray) -> WrittenJobs:
        p = self.plan
        dwell = self.dwell_s(i)
        lines = p.job_lines(i, dwell)
        if lines > self.config.max_lines:
            raise Paused(split_refusal(f"layer {i}", lines, self.config.max_lines) + "; nothing was sent")
        try:
            lj = layer_job_from_plan(p, i, speeds=v, arc=not self.dry_run, dwell_s=dwell,
                                     approach_speed_mm_s=self.process.sequence.approach_speed_mm_s)
            lj.date = datetime.datetime.now(datetime.timezone.utc)
            written = write_layer_job(lj, self.config)
            if p.camera_enabled and int(p.camera_status[i]) == IK_SOLVED:
                cam = camera_job_from_plan(p, i, self.config, date=lj.date)
                written.files.update(cam.files)
                written.camera_job = cam.main
        except JobWriteError as e:
            raise Paused(f"layer {i}: the job does not validate, nothing was sent: {e}") from None
        # segment_lines come in driving order: give the daemon path order.
        _, si = p.traversal(i)
        path_lines: list[Any] = [None] * p.n_segments
        for k, entry in enumerate(written.segment_lines):
            path_lines[int(si[k])] = entry
        written.segment_lines = path_lines
        return written
