"""Typed structure of an INFORM job (``.JBI``) and its canonical text form.

A :class:`Job` holds the header lines in order, the position variables (``C``, ``BC``, ``EC``, ``P``,
``BP``, ``EX``) with their position type (``PULSE`` or ``RECTAN``), and the instructions. Motion
instructions are parsed into :class:`Motion` (op, targets, speed, ``PL=``, other tags, and the
``+MOVJ`` of an independently moved station); everything else keeps its words. :func:`format_job` is
the inverse of :func:`arcloop.inform.parser.parse_job` for any job the writer produces (tested), and
gives a semantically equal job for hand-written ones (spacing is normalised).

Line numbers: ``file_line`` is 1-based in the file (for messages); ``index`` is the controller's job
line (``NOP`` = 0), which the state stream reports.
"""
from __future__ import annotations

from dataclasses import dataclass, field

#: NPOS order: C (robot), BC (base axes), EC (station), P (position variables), BP, EX
NPOS_KINDS = ("C", "BC", "EC", "P", "BP", "EX")

#: instructions the parser and the emulator know; anything else is reported by the validator
MOTION_OPS = ("MOVJ", "MOVL", "MOVC", "MOVS", "IMOV", "SMOVJ", "SMOVL", "SMOVC")
KNOWN_OPS = MOTION_OPS + ("NOP", "END", "ARCON", "ARCOF", "ARCSET", "CALL", "JUMP", "RET", "TIMER", "DOUT",
                          "DIN", "WAIT", "SET", "ADD", "SUB", "INC", "DEC", "PULSE", "PAUSE", "CWAIT",
                          "WVON", "WVOF", "SPEED", "SFTON", "SFTOF", "'", "*")


@dataclass
class Position:
    kind: str                    #: C, BC, EC, P, BP or EX
    index: int
    values: tuple[float, ...]    #: pulses (PULSE) or mm / deg (RECTAN)
    postype: str                 #: PULSE, ROBOT, BASE, USER, TOOL
    rectan: bool                 #: True: RECTAN (Cartesian), False: PULSE
    file_line: int = 0
    digits: int = 5              #: digits of the index as written (C00000: 5)
    value_texts: tuple[str, ...] = ()  #: the numbers as written (for exact round trips)
    tool: int | None = None
    user: int | None = None
    rconf: str | None = None

    @property
    def name(self) -> str:
        return f"{self.kind}{self.index:0{self.digits}d}"

    def key(self) -> tuple[str, int]:
        return (self.kind, self.index)


@dataclass
class Motion:
    op: str                               #: MOVJ, MOVL, SMOVL, ...
    targets: list[str]                    #: position names as written (C00003, EC00003, P001)
    speed_tag: str | None = None          #: V, VJ, VR, VE or None
    speed_text: str | None = None         #: the number as written ("9.3")
    pl: int | None = None                 #: PL= (0..8), None: not given
    tags: list[str] = field(default_factory=list)   #: other words (ACC=, DEC=, NWAIT, ...)
    plus: Motion | None = None            #: "+MOVJ EC00001 VJ=10.0" (independent station)

    @property
    def speed(self) -> float | None:
        return float(self.speed_text) if self.speed_text is not None else None

    def format(self) -> str:
        words = [self.op, *self.targets]
        if self.speed_tag is not None:
            words.append(f"{self.speed_tag}={self.speed_text}")
        if self.pl is not None:
            words.append(f"PL={self.pl}")
        words += self.tags
        text = " ".join(words)
        if self.plus is not None:
            text += " +" + self.plus.format()
        return text


@dataclass
class Instruction:
    op: str                  #: first word (upper case); "'" for a comment, "*" for a label
    text: str                #: the whole line, whitespace normalised
    file_line: int = 0
    index: int = 0           #: job line (NOP = 0)
    motion: Motion | None = None

    def args(self) -> list[str]:
        return self.text.split()[1:]

    @property
    def condition(self) -> int | None:
        """ASF#(n) / AEF#(n) of ARCON / ARCOF, else None."""
        for w in self.args():
            for tag in ("ASF#(", "AEF#("):
                if w.upper().startswith(tag) and w.endswith(")"):
                    try:
                        return int(w[len(tag):-1])
                    except ValueError:
                        return None
        return None

    @property
    def called_job(self) -> str | None:
        """The job of ``CALL JOB:NAME``, else None."""
        if self.op != "CALL":
            return None
        for w in self.args():
            if w.upper().startswith("JOB:"):
                return w[4:]
        return None


@dataclass
class Job:
    name: str
    npos: tuple[int, ...] | None = None        #: as declared in ///NPOS
    npos_line: int = 0
    pos_header: list[tuple[str, int]] = field(default_factory=list)  #: //POS lines other than ///NPOS (text, file line)
    positions: list[Position] = field(default_factory=list)
    pos_items: list[tuple[str, object]] = field(default_factory=list)  #: ("header", text) / ("pos", Position), in order
    inst_header: list[tuple[str, int]] = field(default_factory=list)  #: ///DATE, ///ATTR, ///GROUPn, ... (text, line)
    instructions: list[Instruction] = field(default_factory=list)
    pre_pos_header: list[str] = field(default_factory=list)   #: lines between //NAME and //POS (///FOLDERNAME)
    has_pos_section: bool = True

    # ---- derived ----------------------------------------------------------------------------
    def header_value(self, key: str) -> str | None:
        """The value of ``///KEY value`` in the //INST header (e.g. 'DATE', 'ATTR', 'GROUP1')."""
        for text, _ in self.inst_header:
            k, _, v = text[3:].partition(" ")
            if k.upper() == key.upper():
                return v.strip()
        return None

    @property
    def groups(self) -> list[list[str]]:
        """Control groups: [['RB1'], ['ST1']] (independent) or [['RB1', 'ST1']] (coordinated)."""
        out = []
        for n in range(1, 9):
            v = self.header_value(f"GROUP{n}")
            if v is None:
                continue
            out.append([g.strip().upper() for g in v.split(",") if g.strip()])
        return out

    @property
    def tool(self) -> int | None:
        for text, _ in self.pos_header:
            if text.upper().startswith("///TOOL"):
                try:
                    return int(text.split()[1])
                except (IndexError, ValueError):
                    return None
        return None

    def position(self, name: str) -> Position | None:
        key = split_position_name(name)
        if key is None:
            return None
        for p in self.positions:
            if p.key() == key:
                return p
        return None

    def counts(self) -> tuple[int, ...]:
        return tuple(sum(1 for p in self.positions if p.kind == k) for k in NPOS_KINDS)

    def motions(self) -> list[Instruction]:
        return [i for i in self.instructions if i.motion is not None]


def split_position_name(name: str) -> tuple[str, int] | None:
    """'C00003' -> ('C', 3); 'EC00001' -> ('EC', 1); 'P001' -> ('P', 1); else None."""
    name = name.strip().upper()
    for kind in ("BC", "EC", "BP", "EX", "C", "P"):
        if name.startswith(kind) and name[len(kind):].isdigit():
            return (kind, int(name[len(kind):]))
    return None


def format_position(p: Position) -> str:
    texts = p.value_texts or tuple(_num(v, p.rectan) for v in p.values)
    return f"{p.name}={','.join(texts)}"


def _num(v: float, rectan: bool) -> str:
    if not rectan:
        return str(int(v))
    return f"{v:.3f}"


def format_job(job: Job, newline: str = "\r\n") -> str:
    """The job as INFORM text (CRLF by default, as on the controller)."""
    lines = ["/JOB", f"//NAME {job.name}", *job.pre_pos_header]
    if job.has_pos_section:
        lines.append("//POS")
        npos = job.npos if job.npos is not None else job.counts()
        lines.append("///NPOS " + ",".join(str(n) for n in npos))
        if job.pos_items:
            for kind, item in job.pos_items:
                lines.append(item if kind == "header" else format_position(item))  # type: ignore[arg-type]
        else:
            lines += [t for t, _ in job.pos_header]
            lines += [format_position(p) for p in job.positions]
    lines.append("//INST")
    lines += [t for t, _ in job.inst_header]
    lines += [i.motion.format() if i.motion is not None else i.text for i in job.instructions]
    return newline.join(lines) + newline
