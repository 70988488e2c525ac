"""Validator of INFORM jobs: every problem with its file line, before a job leaves the supervisor.

Checks: the job name (DX200 rules), ``///NPOS`` against the positions present, duplicate / undefined /
unused positions, position groups against ``///GROUPn`` (RB1 = MA2010, RB2 = MA1440, ST1 = D500B),
speeds (``V=`` never 0 and at 0.1 mm/s; the welding moves -- between ``ARCON`` and ``ARCOF`` -- within
the configured bounds, the moves with the arc off, e.g. approach and retract, within the controller's
range; ``VJ=`` in 0..100 %), ``TIMER T=`` (0.01..655.35 s at 0.01 s), pulse positions against the
joint limits (URDF via :mod:`arcloop.dx200.joint_limits`), unknown instructions, ``NOP`` first, ``END``
last (and nothing after it), ``ARCON`` without ``ARCOF`` (warning), the per-job line limit.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

from arcloop.dx200 import constants as dx
from arcloop.dx200.joint_limits import MachineLimits, load_machine_limits
from arcloop.inform.job import KNOWN_OPS, NPOS_KINDS, Job, split_position_name
from arcloop.inform.parser import InformSyntaxError, parse_job

_NAME_OK = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass
class Issue:
    line: int           #: 1-based file line (0: the file as a whole)
    code: str           #: short machine-readable code, e.g. "npos", "speed", "joint-limit"
    message: str
    severity: str = "error"   #: "error" (the job is refused) or "warning"

    def format(self, source: str) -> str:
        return f"{source}:{self.line}: {self.severity}: [{self.code}] {self.message}"


@dataclass
class ValidationConfig:
    v_min_mm_s: float = dx.SPEED_RESOLUTION_MM_S   #: smallest accepted V= of a welding move (mm/s)
    v_max_mm_s: float = dx.V_MAX_MM_S              #: largest accepted V= of a welding move (mm/s)
    vj_min_percent: float = dx.VJ_MIN_PERCENT
    vj_max_percent: float = dx.VJ_MAX_PERCENT
    max_lines: int = dx.JOB_LINES_MAX              #: lines per job file
    limits: dict[str, MachineLimits] | None = None  #: None: load_machine_limits() (URDF, else table)
    limit_tolerance_rad: float = 1e-6
    require_unused_free: bool = True               #: unused positions are errors (else warnings)


@dataclass
class CheckResult:
    source: str
    job: Job | None
    issues: list[Issue] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not any(i.severity == "error" for i in self.issues)

    @property
    def errors(self) -> list[Issue]:
        return [i for i in self.issues if i.severity == "error"]

    def messages(self) -> list[str]:
        return [i.format(self.source) for i in self.issues]

    def summary(self) -> dict:
        """A JSON-able summary (what ``arcloop jbi check --json`` prints per file)."""
        out: dict = {"file": self.source, "valid": self.ok, "issues": [asdict(i) for i in self.issues]}
        j = self.job
        if j is not None:
            speeds = [i.motion.speed for i in j.motions() if i.motion and i.motion.speed_tag == "V"]
            out.update({
                "name": j.name, "npos": list(j.npos) if j.npos else None, "counts": list(j.counts()),
                "tool": j.tool, "groups": j.groups, "date": j.header_value("DATE"),
                "instructions": len(j.instructions),
                "motions": {op: sum(1 for i in j.motions() if i.op == op) for op in sorted({i.op for i in j.motions()})},
                "arc_conditions": [i.condition for i in j.instructions if i.op == "ARCON"],
                "calls": [i.called_job for i in j.instructions if i.op == "CALL"],
                "v_min_mm_s": min(speeds) if speeds else None, "v_max_mm_s": max(speeds) if speeds else None,
            })
        return out


def job_name_problem(name: str) -> str | None:
    """Why ``name`` is not a valid DX200 job name, or None."""
    if not name:
        return "job name is empty"
    if len(name) > dx.JOB_NAME_MAX_CHARS:
        return f"job name {name!r} has {len(name)} characters, the DX200 allows at most {dx.JOB_NAME_MAX_CHARS}"
    if not _NAME_OK.match(name):
        return f"job name {name!r} may use only letters, digits, '_' and '-'"
    return None


def validate(job: Job, config: ValidationConfig | None = None, *, file_name: str | None = None,
             total_lines: int | None = None) -> list[Issue]:
    """All problems of a parsed job, in file-line order."""
    cfg = config or ValidationConfig()
    limits = cfg.limits if cfg.limits is not None else load_machine_limits()
    issues: list[Issue] = []
    add = lambda line, code, msg, sev="error": issues.append(Issue(line, code, msg, sev))  # noqa: E731

    prob = job_name_problem(job.name)
    if prob:
        add(2, "name", prob)
    if file_name is not None:
        stem = Path(file_name).stem
        if Path(file_name).suffix.upper() != ".JBI":
            add(0, "file-name", f"job file {file_name!r} must end in .JBI")
        if stem.upper() != job.name.upper():
            add(2, "file-name", f"//NAME {job.name} does not match the file name {Path(file_name).name}")
    if total_lines is not None and total_lines > cfg.max_lines:
        add(0, "too-long", f"{total_lines} lines, more than the per-job limit of {cfg.max_lines}: split it under a parent job")

    # ---- positions --------------------------------------------------------------------------
    if job.has_pos_section:
        if job.npos is None:
            add(3, "npos", "//POS has no ///NPOS line")
        else:
            counts = job.counts()
            if tuple(job.npos) != counts:
                diffs = ", ".join(f"{k}: declared {d}, found {c}" for k, d, c in zip(NPOS_KINDS, job.npos, counts) if d != c)
                add(job.npos_line, "npos", f"///NPOS {','.join(map(str, job.npos))} does not match the positions ({diffs})")
    defined: dict[tuple[str, int], int] = {}
    for p in job.positions:
        if p.key() in defined:
            add(p.file_line, "duplicate-position", f"{p.name} is defined twice (first on line {defined[p.key()]})")
        else:
            defined[p.key()] = p.file_line
    used: set[tuple[str, int]] = set()
    group_words = {g for grp in job.groups for g in grp}
    robot_machine = next((dx.GROUP_MACHINE[g] for g in ("RB1", "RB2") if g in group_words), None)
    station_machine = dx.GROUP_MACHINE["ST1"] if "ST1" in group_words else None
    for p in job.positions:
        n_axes = {"C": 6, "P": 6, "EC": 2}.get(p.kind)
        if n_axes is not None and len(p.values) != n_axes and not p.rectan:
            add(p.file_line, "axes", f"{p.name} has {len(p.values)} values, expected {n_axes}")
            continue
        if p.rectan:
            if len(p.values) != 6:
                add(p.file_line, "axes", f"{p.name} (RECTAN) has {len(p.values)} values, expected x,y,z,rx,ry,rz")
            continue
        machine = robot_machine if p.kind in ("C", "P") else station_machine if p.kind == "EC" else None
        if machine is None or machine not in limits:
            continue
        lim = limits[machine]
        q = [math.radians(v / ppd) for v, ppd in zip(p.values, dx.PULSES_PER_DEG[machine])]
        for a, (qa, lo, hi) in enumerate(zip(q, lim.lower_rad, lim.upper_rad)):
            tol = cfg.limit_tolerance_rad
            if qa < lo - tol or qa > hi + tol:
                add(p.file_line, "joint-limit",
                    f"{p.name} axis {a + 1} of {machine} at {qa:.4f} rad ({p.values[a]} pulses) is outside "
                    f"[{lo:.4f}, {hi:.4f}] rad ({Path(lim.source).name if lim.source != 'table' else 'limits table'})")

    # ---- instructions -----------------------------------------------------------------------
    insts = job.instructions
    if not insts:
        add(0, "empty", "no instructions (expected NOP ... END)")
    else:
        if insts[0].op != "NOP":
            add(insts[0].file_line, "nop", f"the first instruction must be NOP, got {insts[0].op}")
        end_at = next((k for k, i in enumerate(insts) if i.op == "END"), None)
        if end_at is None:
            add(insts[-1].file_line, "missing-end", "missing END (the last instruction must be END)")
        elif end_at != len(insts) - 1:
            add(insts[end_at + 1].file_line, "after-end", "instructions after END")
    arc_on_line = None
    for inst in insts:
        if inst.op not in KNOWN_OPS:
            add(inst.file_line, "unknown-instruction", f"unknown instruction {inst.op!r}")
            continue
        if inst.op == "TIMER":
            _check_timer(inst, add)
        if inst.op == "ARCON":
            if arc_on_line is not None:
                add(inst.file_line, "arc", f"ARCON while the arc is already on (since line {arc_on_line})", "warning")
            arc_on_line = inst.file_line
        elif inst.op == "ARCOF":
            if arc_on_line is None:
                add(inst.file_line, "arc", "ARCOF without ARCON", "warning")
            arc_on_line = None
        elif inst.op == "CALL":
            callee = inst.called_job
            if callee is None:
                add(inst.file_line, "call", "CALL expects JOB:<name>")
            elif job_name_problem(callee):
                add(inst.file_line, "call", job_name_problem(callee) or "")
        m = inst.motion
        if m is None:
            continue
        for part, label in ((m, m.op), (m.plus, f"+{m.plus.op}" if m.plus else "")):
            if part is None:
                continue
            if not part.targets:
                add(inst.file_line, "target", f"{label} has no position")
            for t in part.targets:
                key = split_position_name(t)
                if key is None or key not in defined:
                    add(inst.file_line, "undefined-position", f"{label} uses {t}, which is not defined in //POS")
                    continue
                used.add(key)
                if key[0] in ("C", "P") and robot_machine is None:
                    add(inst.file_line, "group", f"{t} moves a robot but no ///GROUPn names RB1 or RB2")
                if key[0] == "EC" and station_machine is None:
                    add(inst.file_line, "group", f"{t} moves a station but no ///GROUPn names ST1")
            is_plus = part is m.plus
            if part.speed_tag is None:
                if not (is_plus and m.op.startswith("S")):   # "SMOVL C V=.. +MOVJ EC" takes the robot's timing
                    add(inst.file_line, "speed", f"{label} has no speed (V= or VJ=)")
                continue
            v = part.speed or 0.0
            if part.speed_tag == "VJ":
                if v <= 0:
                    add(inst.file_line, "speed", f"{label} VJ={part.speed_text}: a speed of 0 never arrives")
                elif not (cfg.vj_min_percent <= v <= cfg.vj_max_percent):
                    add(inst.file_line, "speed", f"{label} VJ={part.speed_text} is outside "
                        f"[{cfg.vj_min_percent}, {cfg.vj_max_percent}] %")
            elif part.speed_tag == "V":
                if v <= 0:
                    add(inst.file_line, "speed", f"{label} V={part.speed_text}: V is never 0 (mm/s, resolution 0.1)")
                elif arc_on_line is not None and not (cfg.v_min_mm_s - 1e-9 <= v <= cfg.v_max_mm_s + 1e-9):
                    add(inst.file_line, "speed", f"{label} V={part.speed_text} mm/s is outside the configured "
                        f"bounds [{cfg.v_min_mm_s}, {cfg.v_max_mm_s}] mm/s of a welding move")
                elif not (dx.SPEED_RESOLUTION_MM_S - 1e-9 <= v <= dx.V_MAX_MM_S + 1e-9):
                    add(inst.file_line, "speed", f"{label} V={part.speed_text} mm/s is outside the controller's "
                        f"range [{dx.SPEED_RESOLUTION_MM_S}, {dx.V_MAX_MM_S}] mm/s")
                elif abs(round(v / dx.SPEED_RESOLUTION_MM_S) * dx.SPEED_RESOLUTION_MM_S - v) > 1e-9:
                    add(inst.file_line, "speed", f"{label} V={part.speed_text}: resolution is 0.1 mm/s")
            if m.pl is not None and not (0 <= m.pl <= 8):
                add(inst.file_line, "pl", f"PL={m.pl} outside 0..8")
    if arc_on_line is not None:
        add(arc_on_line, "arc", "ARCON without a following ARCOF: the arc stays on at the end of the job", "warning")
    unused_sev = "error" if cfg.require_unused_free else "warning"
    for p in job.positions:
        if p.key() not in used:
            add(p.file_line, "unused-position", f"{p.name} is defined but never used", unused_sev)
    issues.sort(key=lambda i: i.line)
    return issues


def _check_timer(inst, add) -> None:
    args = inst.args()
    t = next((w[2:] for w in args if w.upper().startswith("T=")), None)
    try:
        seconds = float(t) if t is not None else math.nan
    except ValueError:
        seconds = math.nan
    if not math.isfinite(seconds):
        add(inst.file_line, "timer", f"TIMER expects T=<seconds>, got {' '.join(args) or 'nothing'}")
    elif not (dx.TIMER_RESOLUTION_S - 1e-9 <= seconds <= dx.TIMER_MAX_S + 1e-9):
        add(inst.file_line, "timer", f"TIMER T={t} is outside {dx.TIMER_RESOLUTION_S}..{dx.TIMER_MAX_S} s "
            f"(a longer pause takes several TIMER lines)")
    elif abs(round(seconds / dx.TIMER_RESOLUTION_S) * dx.TIMER_RESOLUTION_S - seconds) > 1e-9:
        add(inst.file_line, "timer", f"TIMER T={t}: resolution is {dx.TIMER_RESOLUTION_S} s")


def check_text(text: str, source: str = "<job>", config: ValidationConfig | None = None,
               file_name: str | None = None) -> CheckResult:
    """Parse + validate; a syntax error becomes one issue at its line. A text of more than 10x the
    per-job line limit is refused as too long before it is parsed (a million lines would take
    half a minute to parse for the same verdict)."""
    cfg = config or ValidationConfig()
    n_lines = text.rstrip("\r\n").count("\n") + 1
    if n_lines > 10 * cfg.max_lines:
        return CheckResult(source, None, [Issue(0, "too-long", f"{n_lines} lines, more than the per-job limit of "
                                                f"{cfg.max_lines}: split it under a parent job (not parsed)")])
    try:
        job = parse_job(text, source)
    except InformSyntaxError as e:
        return CheckResult(source, None, [Issue(e.line, "syntax", e.message)])
    return CheckResult(source, job, validate(job, config, file_name=file_name, total_lines=n_lines))


def check_file(path: str | Path, config: ValidationConfig | None = None) -> CheckResult:
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        return CheckResult(str(p), None, [Issue(0, "io", f"cannot read: {e.strerror}")])
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        return CheckResult(str(p), None, [Issue(line, "encoding", "not ASCII text (the DX200 reads single-byte text)")])
    return check_text(text, str(p), config, file_name=p.name)


def summary_json(results: list[CheckResult]) -> str:
    return json.dumps([r.summary() for r in results], indent=1)
