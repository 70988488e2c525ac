"""A planned part as the sequencer sees it: one dict per layer, and the job writer of its layers.

Frames (docs/frames.md): X_SP is the part frame P in the positioner table frame S, fixed for the
whole build; the daemon needs it with the rotation axis to flatten each flame point into a height.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from arcloop.inform.from_plan import layer_job_from_plan
from arcloop.inform.writer import JobWriteError, WrittenJobs, write_layer_job
from arcloop.loop.sequencer import Paused
from arcloop.loop.store import BuildStore
from arcloop.plan.plan import Plan


class PlanLayers:
    """The sequencer's view of the plan (one dict per layer), with the daemon's geometry."""

    def __init__(self, plan: Plan, store: BuildStore, core: Any, model: Any, layers: int) -> None:
        self.plan = plan
        self.store = store
        self.layers = layers
        X_WS0 = core.forward_kinematics(model, "d500b", np.asarray(plan.q_pos[0, 0], float))
        self.X_SP = np.linalg.inv(X_WS0) @ np.asarray(plan.X_WP[0], float)

    def layer(self, i: int) -> dict:
        p = self.plan
        offset = float(self.store.meta("height_offset_mm", 0.0))
        return {"h_d": p.h_d[i], "dh_nom": p.dh_nom[i], "v_nom": p.v_nom[i], "direction": int(p.directions[i]),
                "is_base": bool(p.is_base[i]),
                "geometry": {"axis_point_mm": np.asarray(p.axis_point_P, float).tolist(),
                             "axis_dir": np.asarray(p.axis_dir_P, float).tolist(),
                             "layer_angle_rad": float(p.layer_angle_rad),
                             "base_thickness_mm": float(p.base_thickness_mm),
                             "X_SP": self.X_SP.tolist(), "height_offset_mm": offset}}


class PlanJobWriter:
    """Writes and validates one layer's INFORM job from the plan and the layer's speeds, or pauses."""

    def __init__(self, plan: Plan, feed_ipm: float) -> None:
        self.plan = plan
        self.feed_ipm = feed_ipm

    def __call__(self, i: int, pl: dict, v: np.ndarray) -> WrittenJobs:
        try:
            written = write_layer_job(layer_job_from_plan(self.plan, i, speeds=v, feed_ipm=self.feed_ipm))
        except JobWriteError as e:
            raise Paused(f"layer {i}: the job does not validate, nothing was sent: {e}") from None
        # segment_lines come in driving order: give the daemon path order.
        _, si = self.plan.traversal(i)
        path_lines: list[Any] = [None] * self.plan.n_segments
        for k, entry in enumerate(written.segment_lines):
            path_lines[int(si[k])] = entry
        written.segment_lines = path_lines
        return written
