"""Parser of INFORM job text (``.JBI``) into :class:`arcloop.inform.job.Job`.

Accepts CRLF or LF. Structure problems that leave no job to check (no ``/JOB``, no ``//NAME``,
a malformed position line, ``//INST`` missing) raise :class:`InformSyntaxError` with the 1-based file
line; everything the validator can judge (unknown instructions, a missing ``END``, bad speeds,
NPOS mismatches) is parsed leniently and reported by :mod:`arcloop.inform.validate`.
"""
from __future__ import annotations

import re

from arcloop.inform.job import KNOWN_OPS, MOTION_OPS, Instruction, Job, Motion, Position, split_position_name

_POS_LINE = re.compile(r"^(C|BC|EC|P|BP|EX)(\d+)=(.*)$")
_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")
_INTEGER = re.compile(r"^[+-]?\d+$")
# a pulse position's values as the writer puts them (integers, commas, no spaces): one match for the line
_INTEGER_LIST = re.compile(r"[+-]?\d+(?:,[+-]?\d+)*")
_SPEED_TAGS = ("V", "VJ", "VR", "VE")


class InformSyntaxError(ValueError):
    """Text that is not an INFORM job; ``line`` is the 1-based line in the file."""

    def __init__(self, source: str, line: int, message: str) -> None:
        super().__init__(f"{source}:{line}: {message}")
        self.source = source
        self.line = line
        self.message = message


def _split_motion(words: list[str], source: str, line: int) -> Motion:
    m = Motion(op=words[0].upper(), targets=[])
    for w in words[1:]:
        key, eq, val = w.partition("=")
        ku = key.upper()
        if eq and ku in _SPEED_TAGS:
            if not _NUMBER.match(val):
                raise InformSyntaxError(source, line, f"{ku}= expects a number, got {val!r}")
            m.speed_tag, m.speed_text = ku, val
        elif eq and ku == "PL":
            if not val.isdigit():
                raise InformSyntaxError(source, line, f"PL= expects an integer 0..8, got {val!r}")
            m.pl = int(val)
        elif not eq and split_position_name(w) is not None and not m.speed_tag:
            m.targets.append(w.upper())
        else:
            m.tags.append(w)
    return m


def parse_instruction(text: str, source: str = "<job>", line: int = 0, index: int = 0) -> Instruction:
    """One instruction line (whitespace normalised) into an :class:`Instruction`."""
    stripped = text.strip()
    if stripped.startswith("'"):
        return Instruction(op="'", text=stripped, file_line=line, index=index)
    if stripped.startswith("*"):
        return Instruction(op="*", text=stripped, file_line=line, index=index)
    norm = " ".join(stripped.split())
    # "+MOVJ" may follow after any spacing; split the main and the plus part
    main, plus_sep, plus = norm.partition(" +")
    words = main.split()
    op = words[0].upper() if words else ""
    inst = Instruction(op=op, text=norm, file_line=line, index=index)
    if op in MOTION_OPS:
        inst.motion = _split_motion(words, source, line)
        if plus_sep:
            pw = plus.split()
            if not pw or pw[0].upper() not in MOTION_OPS:
                raise InformSyntaxError(source, line, f"expected a motion after '+', got {plus!r}")
            inst.motion.plus = _split_motion(pw, source, line)
        inst.text = inst.motion.format()
    return inst


def parse_job(text: str, source: str = "<job>") -> Job:
    """Parses INFORM text; raises :class:`InformSyntaxError` (with the file line) on broken structure."""
    if "\x00" in text:
        raise InformSyntaxError(source, 1, "binary data (NUL byte) in a job file")
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    if not lines or lines[0].strip() != "/JOB":
        raise InformSyntaxError(source, 1, "expected '/JOB' on the first line")
    if len(lines) < 2 or not lines[1].startswith("//NAME "):
        raise InformSyntaxError(source, 2, "expected '//NAME <job name>' on the second line")
    job = Job(name=lines[1][len("//NAME "):].strip())
    i = 2
    while i < len(lines) and lines[i].startswith("///"):
        job.pre_pos_header.append(lines[i].strip())
        i += 1
    section = None
    postype, rectan, tool, user, rconf = "PULSE", False, None, None, None
    job.has_pos_section = False
    index = 0
    for n in range(i, len(lines)):
        ln = n + 1
        raw = lines[n]
        s = raw.strip()
        if s == "":
            raise InformSyntaxError(source, ln, "empty line")
        if s == "//POS":
            if section is not None:
                raise InformSyntaxError(source, ln, "'//POS' must come before '//INST' and only once")
            section = "POS"
            job.has_pos_section = True
            continue
        if s == "//INST":
            if section == "INST":
                raise InformSyntaxError(source, ln, "second '//INST'")
            section = "INST"
            continue
        if section is None:
            raise InformSyntaxError(source, ln, f"expected '//POS' or '//INST', got {s!r}")
        if section == "POS":
            if s.startswith("///"):
                key, _, val = s[3:].partition(" ")
                key = key.upper()
                if key == "NPOS":
                    try:
                        job.npos = tuple(int(x) for x in val.split(","))
                    except ValueError:
                        raise InformSyntaxError(source, ln, f"///NPOS expects 6 integers, got {val!r}") from None
                    if len(job.npos) != 6:
                        raise InformSyntaxError(source, ln, f"///NPOS expects 6 integers, got {len(job.npos)}")
                    job.npos_line = ln
                    continue
                if key == "POSTYPE":
                    postype = val.strip().upper()
                elif key == "PULSE":
                    rectan = False
                elif key == "RECTAN":
                    rectan = True
                elif key == "TOOL":
                    tool = _int(val, source, ln, "///TOOL")
                elif key == "USER":
                    user = _int(val, source, ln, "///USER")
                elif key == "RCONF":
                    rconf = val.strip()
                job.pos_header.append((s, ln))
                job.pos_items.append(("header", s))
                continue
            m = _POS_LINE.match(s)
            if not m:
                raise InformSyntaxError(source, ln, f"expected a position 'C00000=p1,...' or a '///' line, got {s!r}")
            kind, digits, vals = m.group(1), m.group(2), m.group(3)
            if not rectan and _INTEGER_LIST.fullmatch(vals):
                # the common case in one match: what the general path below gives it, value for value
                texts = tuple(vals.split(","))
                values: tuple = tuple(map(int, texts))
            else:
                texts = tuple(v.strip() for v in vals.split(","))
                if not texts or not all(_NUMBER.match(t) for t in texts):
                    raise InformSyntaxError(source, ln,
                                            f"{kind}{digits}: expected comma-separated numbers, got {vals!r}")
                if not rectan and not all(_INTEGER.match(t) for t in texts):
                    raise InformSyntaxError(source, ln, f"{kind}{digits}: pulse values must be integers, got {vals!r}")
                values = tuple(float(t) if ("." in t or "e" in t.lower()) else int(t) for t in texts)
            p = Position(kind=kind, index=int(digits), values=values, postype=postype, rectan=rectan,
                         file_line=ln, digits=len(digits), value_texts=texts, tool=tool, user=user, rconf=rconf)
            job.positions.append(p)
            job.pos_items.append(("pos", p))
            continue
        # INST section
        if s.startswith("///") and not job.instructions:
            job.inst_header.append((s, ln))
            continue
        inst = parse_instruction(s, source, ln, index)
        job.instructions.append(inst)
        index += 1
    if section != "INST":
        raise InformSyntaxError(source, len(lines), "missing '//INST' section")
    return job


def _int(val: str, source: str, line: int, what: str) -> int:
    try:
        return int(val.strip())
    except ValueError:
        raise InformSyntaxError(source, line, f"{what} expects an integer, got {val!r}") from None


def is_known_op(op: str) -> bool:
    return op in KNOWN_OPS
