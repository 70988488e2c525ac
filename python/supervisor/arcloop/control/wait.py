"""arcloop's interpass rule: a wait on the controller before every layer but the first.

Why: the part heats up layer after layer; a hot part deposits less at a given speed (the hot
model), so where the plan already asks for the slowest speed (the thick side of a bent tube)
a hot part has no speed left to make up the arc start's deficit, and the seam sinks layer
after layer (docs/control.md, measured). Cooling before the layer gives the slowest speed its
margin back. The wait is a job (TIMER, no motion), written and validated like every job and
run through the sequencer's job watch (:meth:`arcloop.loop.sequencer.Sequencer.run_extra_job`),
so the controller's clock counts it and the twin's part cools by it.
"""
from __future__ import annotations

from typing import Any, Callable

from arcloop.loop.job_watch import JobVerdict

DwellWriter = Callable[[int, float], Any]
JobRunner = Callable[[int, Any, str], JobVerdict]


class InterpassWait:
    def __init__(self, seconds: float, dwell_job: DwellWriter, store: Any,
                 then: Callable[[int, JobRunner], None] | None = None) -> None:
        if not seconds >= 0:
            raise ValueError(f"interpass wait: expected seconds >= 0, got {seconds!r}")
        self.seconds = float(seconds)
        self.dwell_job = dwell_job
        self.store = store
        self.then = then     #: another rule after this one (the process's IR rule)
        self._prepared: tuple[int, Any] | None = None

    def prepare(self, i: int) -> Any | None:
        """The wait job this rule will run before layer ``i`` (None: none), written now so that the layer's
        upload can carry it; :meth:`__call__` runs this same job."""
        if not (i > 0 and self.seconds > 0):
            return None
        if self._prepared is None or self._prepared[0] != i:
            self._prepared = (i, self.dwell_job(i, self.seconds))
        return self._prepared[1]

    def __call__(self, i: int, run: JobRunner) -> None:
        job = self.prepare(i)
        if job is not None:
            run(i, job, "interpass wait")
            self.store.event("interpass", f"layer {i}: waited {self.seconds:g} s (controller arcloop)", layer=i,
                             data={"waited_s": self.seconds, "rule": "arcloop"})
        if self.then is not None:
            self.then(i, run)
