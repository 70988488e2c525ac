"""A planned layer (``arcloop.plan.plan.Plan``) as a :class:`LayerJob` for the writer.

The plan holds joints per segment endpoint in path order and a driving direction per layer; the job
needs them in driving order: point ``pi[0]`` first, segment ``si[k]`` from ``pi[k]`` to ``pi[k+1]``
(``Plan.traversal``). Speeds default to the plan's nominal speeds of that layer (the closed loop passes
its own, one per segment in *path* order, like ``Plan.v_nom``).
"""
from __future__ import annotations

import numpy as np

from arcloop.dx200 import constants as dx
from arcloop.inform.writer import JobWriteError, LayerJob


def layer_job_from_plan(plan, layer: int, speeds: np.ndarray | None = None, name: str | None = None,
                        weld_condition: int | None = None, feed_ipm: float = 160.0) -> LayerJob:
    """LayerJob of ``plan`` layer ``layer``; raises JobWriteError if a point of it is unreachable."""
    if not (0 <= layer < plan.n_layers):
        raise JobWriteError(f"layer: expected 0..{plan.n_layers - 1}, got {layer}")
    reach = np.asarray(plan.reachable[layer])
    if not reach.all():
        bad = np.flatnonzero(~reach)
        raise JobWriteError(f"layer {layer}: points {bad.tolist()[:10]} are unreachable or outside joint limits")
    n = plan.n_segments
    v = np.asarray(plan.v_nom[layer] if speeds is None else speeds, float)
    if v.shape != (n,):
        raise JobWriteError(f"speeds: expected {n} values (one per segment, path order), got {list(v.shape)}")
    pi, si = plan.traversal(layer)
    return LayerJob(
        name=name or f"{plan.part_name}_L{layer:03d}",
        robot_q=np.asarray(plan.q_robot[layer])[pi], station_q=np.asarray(plan.q_pos[layer])[pi],
        speeds=v[si], weld_condition=int(weld_condition or dx.weld_condition_number(feed_ipm)),
        comment=f"{plan.part_name} layer {layer} of {plan.n_layers - 1}, direction {int(plan.directions[layer]):+d}")
