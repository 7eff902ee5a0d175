"""Parser for USAF Digital DATCOM output (``*.out``) files.

Reads the six analyses the SRC aerodynamic database is built from (thesis
3.2.2 and Appendix C): static longitudinal/lateral characteristics, dynamic
derivatives, differential elevon (rolling moment), symmetric elevon and split
flap (increments due to deflection, induced-drag increment against alpha),
and the trim study.

The parser only turns text into numbers; it applies no fills. Every cell
keeps a :class:`Mark` saying what DATCOM printed there, so that the fills of
the thesis' importers (first-row derivatives copied down, ``NDM`` -> 0, XCP at
alpha 0 interpolated) are explicit, counted steps in :mod:`sim.aero.build`.
Values are NaN wherever DATCOM printed no number (blank, ``NDM``, ``NaN``,
``******``) and +-inf for ``Infinity``; the marks tell those apart.

Anything inside a data page that the parser does not recognise raises
:class:`DatcomParseError` naming the file and the 1-based line. Text outside
the data pages (licence banner, echo of the input cards, "Return to main
program" traces) is not data and is skipped.

The flight condition of every case is taken from the Mach number and
altitude columns of its header only: DATCOM prints wrong pressure,
temperature and Reynolds number in the header of the high-lift and trim
pages.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

__all__ = [
    "DatcomParseError",
    "Mark",
    "Table",
    "Case",
    "KINDS",
    "parse_file",
    "parse_text",
]


class DatcomParseError(ValueError):
    """A DATCOM output file could not be parsed; the message names file and line."""

    def __init__(self, path: str | Path, line: int, problem: str):
        self.path = str(path)
        self.line = int(line)
        self.problem = problem
        super().__init__(f"{self.path}:{self.line}: {problem}")

    def __reduce__(self):  # picklable with its arguments (worker processes)
        return (type(self), (self.path, self.line, self.problem))


class Mark(IntEnum):
    """What DATCOM printed in a table cell."""

    NUM = 0  #: a number
    BLANK = 1  #: nothing (derivatives printed on the first alpha row only)
    NDM = 2  #: "NDM": no DATCOM method exists
    NAN = 3  #: "NaN": the computation failed
    STARS = 4  #: "******": the value did not fit the Fortran field
    NEG_INF = 5  #: "-Infinity"
    POS_INF = 6  #: "Infinity"


#: Case kinds, one per analysis.
KINDS = ("static", "dynamic", "diff_elevon", "sym_elevon", "split_flap", "trim")


@dataclass(frozen=True)
class Table:
    """One numeric table of a DATCOM page.

    Attributes
    ----------
    key_name : str
        Name of the first (row key) column, e.g. ``"ALPHA"`` or ``"DELTA"``.
    key : ndarray, shape (n,)
        Row key values (always plain numbers).
    names : tuple of str
        Names of the value columns. For the tables against deflection
        (differential elevon, induced-drag increment) these are the printed
        deflections and ``col_axis`` holds them as numbers.
    values : ndarray, shape (n, m)
        Cell values: NaN where no number was printed, +-inf for Infinity.
    marks : ndarray of uint8, shape (n, m)
        :class:`Mark` of every cell.
    lines : ndarray of int, shape (n,)
        1-based line number of every row in the file.
    col_axis : ndarray or None
        Numeric column axis (deflections, deg) where the columns are one.
    """

    key_name: str
    key: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    marks: np.ndarray
    lines: np.ndarray
    col_axis: np.ndarray | None = None

    def column(self, name: str) -> np.ndarray:
        """Values of the column ``name``."""
        return self.values[:, self.names.index(name)]

    def column_marks(self, name: str) -> np.ndarray:
        """Marks of the column ``name``."""
        return self.marks[:, self.names.index(name)]


@dataclass
class Case:
    """One DATCOM output page: one analysis at one flight condition.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    mach : float
        Mach number from the page header.
    alt_m : float
        Altitude (m) from the page header.
    velocity_mps : float
        True airspeed (m/s) from the page header.
    caseid : str
        The CASEID text printed on the page ("" where DATCOM prints none).
    configuration : str
        The configuration line (e.g. ``"WING SPLIT FLAP CONFIGURATION"``).
    path : str
        File the page came from.
    line : int
        1-based line number of the page's first line.
    tables : dict of str to Table
        ``static``: ``"coefficients"`` (and ``"downwash"`` when printed);
        ``dynamic``: ``"derivatives"``; ``diff_elevon``: ``"rolling_moment"``;
        ``sym_elevon``/``split_flap``: ``"increments"``, ``"dcdi"``;
        ``trim``: ``"tail"``, ``"wbt"``.
    extra : dict
        Other printed numbers, e.g. the trim page's level-flight point.
    """

    kind: str
    mach: float
    alt_m: float
    velocity_mps: float
    caseid: str
    configuration: str
    path: str
    line: int
    tables: dict[str, Table] = field(default_factory=dict)
    extra: dict[str, object] = field(default_factory=dict)


# ---------------------------------------------------------------------------
# Tokens

_NUM_RE = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[EeDd][-+]?\d+)?")
_STARS_RE = re.compile(r"\*+")
_TOKEN_RE = re.compile(r"\S+")

_MARKERS = {
    "NDM": (Mark.NDM, np.nan),
    "NaN": (Mark.NAN, np.nan),
    "-Infinity": (Mark.NEG_INF, -np.inf),
    "Infinity": (Mark.POS_INF, np.inf),
    "+Infinity": (Mark.POS_INF, np.inf),
}


def _token_value(tok: str) -> tuple[Mark, float] | None:
    """Mark and value of one printed cell, or None if it is not a DATCOM cell."""
    if _NUM_RE.fullmatch(tok):
        # Fortran may print D exponents; Python only reads E.
        return Mark.NUM, float(tok.replace("D", "E").replace("d", "e"))
    if tok in _MARKERS:
        return _MARKERS[tok]
    if _STARS_RE.fullmatch(tok):
        return Mark.STARS, np.nan
    return None


def _is_number(tok: str) -> bool:
    return _NUM_RE.fullmatch(tok) is not None


# ---------------------------------------------------------------------------
# Page layouts

_STATIC_NAMES = ("CD", "CL", "CM", "CN", "CA", "XCP", "CLA", "CMA", "CYB", "CNB", "CLB")
_DYNAMIC_NAMES = ("CLQ", "CMQ", "CLAD", "CMAD", "CLP", "CYP", "CNP", "CNR", "CLR")
_DOWNWASH_NAMES = ("Q/QINF", "EPSLON", "D(EPSLON)/D(ALPHA)")
_INCREMENT_HEADER = ("DELTA", "D(CL)", "D(CM)", "D(CL", "MAX)", "D(CD", "MIN)",
                     "(CLA)D", "(CH)A", "(CH)D")
_INCREMENT_NAMES = ("D(CL)", "D(CM)", "D(CL MAX)", "D(CD MIN)", "(CLA)D", "(CH)A", "(CH)D")
_TRIM_HEADER = ("ALPHA", "CD", "CL", "CM", "HM", "ALIHT", "CD", "CL", "CM", "HM")
#: Trim table columns: untrimmed tail coefficients, then the tail incidence
#: for trim (ALIHT, deg) and the tail coefficients at that incidence.
_TRIM_NAMES = ("CD_u", "CL_u", "CM_u", "HM_u", "ALIHT", "CD_t", "CL_t", "CM_t", "HM_t")

_PAGE_START = "AUTOMATED STABILITY AND CONTROL METHODS"
_TITLE_STATIC = "CHARACTERISTICS AT ANGLE OF ATTACK AND IN SIDESLIP"
_TITLE_DYNAMIC = "DYNAMIC DERIVATIVES"
_TITLE_HIGHLIFT = "CHARACTERISTICS OF HIGH LIFT AND CONTROL DEVICES"
_AIRFRAME_CONFIGS = (
    "WING-BODY-VERTICAL TAIL-HORIZONTAL TAIL CONFIGURATION",
    "WING-BODY-VERTICAL TAIL CONFIGURATION",
)
_HIGHLIFT_CONFIGS = {
    "DIFFERENTIALLY DEFLECTED HORIZONTAL STABILIZER CONFIGURATION": "diff_elevon",
    "TAIL PLAIN TRAILING-EDGE FLAP CONFIGURATION": "sym_elevon",
    "WING SPLIT FLAP CONFIGURATION": "split_flap",
    "WING-BODY-VERTICAL TAIL-ALL MOVABLE HORIZONTAL STABILIZER TRIM CONFIGURATION": "trim",
}
# Pages (carriage control '1') that carry no tables.
_NON_DATA_PAGES = (
    "CONERR - INPUT ERROR CHECKING",
    "THE FOLLOWING IS A LIST OF ALL INPUT CARDS FOR THIS CASE.",
    "END OF JOB.",
)
_END_OF_JOB = "1 END OF JOB."

# Lines DATCOM prints after the tables of a page; anything else there is an error.
_TRAILER_RES = tuple(
    re.compile(p)
    for p in (
        r"0\*\*\* ?NDM PRINTED WHEN NO DATCOM METHODS EXIST",
        r"0\*\*\* VEHICLE WEIGHT = *(\S+) N\.",
        r"0\*\*\* LEVEL FLIGHT LIFT COEFFICIENT = *\S+",
        r"0\*\*\* REQUIRED LIFT COEFFICIENT EXCEEDS RANGE OF TRIM DATA",
        r"0\*NOTE\*\* ANGLES OF ATTACK WHERE NO OUTPUT EXISTS INDICATES LACK OF CONTROL MOMENT",
        r" Return to main program from \w+",
    )
)


class _Reader:
    """Line cursor over one file with error reporting."""

    def __init__(self, lines: list[str], path: str):
        self.lines = lines
        self.path = path
        self.i = 0  # 0-based index of the next line

    def error(self, problem: str, index: int | None = None) -> DatcomParseError:
        idx = self.i if index is None else index
        idx = min(max(idx, 0), max(len(self.lines) - 1, 0))
        return DatcomParseError(self.path, idx + 1, problem)

    def at_end(self) -> bool:
        return self.i >= len(self.lines)

    def peek(self) -> str:
        if self.at_end():
            raise self.error("unexpected end of file (truncated?)", len(self.lines) - 1)
        return self.lines[self.i]

    def next(self) -> str:
        line = self.peek()
        self.i += 1
        return line

    def skip_blank(self) -> None:
        # '0' alone is Fortran carriage control for an empty double-spaced line.
        while not self.at_end() and self.lines[self.i].strip() in ("", "0"):
            self.i += 1

    def expect(self, pattern: str, what: str) -> re.Match:
        self.skip_blank()
        line = self.peek()
        m = re.fullmatch(pattern, line.rstrip())
        if m is None:
            raise self.error(f"expected {what}, found {line.strip()[:60]!r}")
        self.i += 1
        return m

    def expect_header(self, names: tuple[str, ...], what: str, prefix: str = "0") -> None:
        self.skip_blank()
        line = self.peek().rstrip()
        if not line.startswith(prefix) or tuple(line[len(prefix):].split()) != names:
            raise self.error(f"expected {what} header {' '.join(names)!r}, found "
                             f"{line.strip()[:60]!r}")
        self.i += 1


def _is_data_row(line: str) -> bool:
    # Table rows have carriage control ' ' and start with a number (the row key).
    if not line.startswith(" "):
        return False
    parts = line.split(None, 1)
    return bool(parts) and _is_number(parts[0])


def _read_table(r: _Reader, key_name: str, names: tuple[str, ...],
                col_axis: np.ndarray | None = None) -> Table:
    """Read consecutive data rows as a fixed-column table.

    DATCOM prints Fortran fields right-aligned. The first row of every table
    is complete, so its token ends give the field edges; later rows may leave
    fields blank (first-row-only derivatives). A token belongs to the field
    whose span contains it; a token that straddles two fields is an error.
    """
    r.skip_blank()
    ncol = len(names) + 1
    rows: list[int] = []
    while not r.at_end() and _is_data_row(r.lines[r.i]):
        rows.append(r.i)
        r.i += 1
    if not rows:
        if r.at_end():
            raise r.error("unexpected end of file (truncated?) where a table was expected",
                          len(r.lines) - 1)
        raise r.error(f"expected rows of the {key_name} table, found "
                      f"{r.lines[r.i].strip()[:60]!r}")
    first = list(_TOKEN_RE.finditer(r.lines[rows[0]]))
    if len(first) != ncol:
        raise r.error(f"first row of the table must have {ncol} fields, has {len(first)}",
                      rows[0])
    edges = [m.end() for m in first]
    starts = [0] + edges[:-1]
    n = len(rows)
    values = np.full((n, ncol), np.nan)
    marks = np.full((n, ncol), Mark.BLANK, dtype=np.uint8)
    for k, idx in enumerate(rows):
        line = r.lines[idx]
        for m in _TOKEN_RE.finditer(line):
            j = next((j for j in range(ncol) if m.end() <= edges[j]), None)
            if j is None or m.start() < starts[j]:
                raise r.error(f"field {m.group()!r} at column {m.start() + 1} is not aligned "
                              "with the table's columns", idx)
            if marks[k, j] != Mark.BLANK:
                raise r.error(f"two values in one field ({m.group()!r})", idx)
            parsed = _token_value(m.group())
            if parsed is None:
                col = (key_name, *names)[j]
                raise r.error(f"unrecognised value {m.group()!r} in column {col!r}", idx)
            marks[k, j], values[k, j] = parsed
        if marks[k, 0] != Mark.NUM:
            raise r.error(f"row key {key_name} is not a number", idx)
    return Table(
        key_name=key_name,
        key=values[:, 0].copy(),
        names=names,
        values=values[:, 1:].copy(),
        marks=marks[:, 1:].copy(),
        lines=np.asarray(rows, dtype=np.int64) + 1,
        col_axis=col_axis,
    )


def _number_list(r: _Reader, text: str, what: str) -> np.ndarray:
    toks = text.split()
    if not toks or not all(_is_number(t) for t in toks):
        raise r.error(f"expected a list of numbers for {what}, found {text.strip()[:60]!r}",
                      r.i - 1)
    return np.array([float(t) for t in toks])


def _check_trailer(r: _Reader) -> None:
    """Consume the rest of a page; only known trailer lines are allowed."""
    while not r.at_end() and not r.lines[r.i].startswith("1"):
        line = r.lines[r.i].rstrip()
        if line.strip() in ("", "0") or any(p.fullmatch(line) for p in _TRAILER_RES):
            r.i += 1
            continue
        raise r.error(f"unrecognised line in a data page: {line.strip()[:60]!r}")


# ---------------------------------------------------------------------------
# Page parsers


def _parse_static(r: _Reader, case: Case) -> None:
    r.expect(r"0\s+-+DERIVATIVE \(PER DEGREE\)-+", "'DERIVATIVE (PER DEGREE)'")
    r.expect_header(("ALPHA",) + _STATIC_NAMES, "static coefficient")
    case.tables["coefficients"] = _read_table(r, "ALPHA", _STATIC_NAMES)
    r.skip_blank()
    if not r.at_end() and r.peek().startswith("0") and "Q/QINF" in r.peek():
        r.expect_header(("ALPHA",) + _DOWNWASH_NAMES, "downwash")
        case.tables["downwash"] = _read_table(r, "ALPHA", _DOWNWASH_NAMES)


def _parse_dynamic(r: _Reader, case: Case) -> None:
    r.expect(r"\s+DYNAMIC DERIVATIVES \(PER DEGREE\)", "'DYNAMIC DERIVATIVES (PER DEGREE)'")
    r.expect(r"0\s+-+PITCHING-+\s+-+ACCELERATION-+\s+-+ROLLING-+\s+-+YAWING-+",
             "the dynamic derivative group header")
    r.expect_header(("ALPHA",) + _DYNAMIC_NAMES, "dynamic derivative")
    case.tables["derivatives"] = _read_table(r, "ALPHA", _DYNAMIC_NAMES)


def _parse_diff_elevon(r: _Reader, case: Case) -> None:
    r.expect(r"0\s+-+ROLLING-MOMENT COEFFICIENT DUE TO DEFLECTION-+",
             "'ROLLING-MOMENT COEFFICIENT DUE TO DEFLECTION'")
    m = r.expect(r"0\(DELTAL-DELTAR\)=(.*)", "the (DELTAL-DELTAR)= deflection list")
    defl = _number_list(r, m.group(1), "(DELTAL-DELTAR)")
    r.expect(r"0ALPHA", "'ALPHA'")
    names = tuple(f"{d:g}" for d in defl)
    case.tables["rolling_moment"] = _read_table(r, "ALPHA", names, col_axis=defl)


def _parse_flap(r: _Reader, case: Case) -> None:
    r.expect(r"0\s+-+INCREMENTS DUE TO DEFLECTION-+\s+-+DERIVATIVES \(PER DEGREE\)-+",
             "'INCREMENTS DUE TO DEFLECTION'")
    r.expect_header(_INCREMENT_HEADER, "increment")
    case.tables["increments"] = _read_table(r, "DELTA", _INCREMENT_NAMES)
    r.expect(r"0\s+\*\*\* NOTE \* HINGE MOMENT DERIVATIVES ARE BASED ON TWICE THE AREA-MOMENT"
             r" OF THE CONTROL ABOUT ITS HINGE LINE", "the hinge-moment note")
    r.expect(r"0\s+-+ INDUCED DRAG COEFFICIENT INCREMENT , D\(CDI\) , DUE TO DEFLECTION -+",
             "'INDUCED DRAG COEFFICIENT INCREMENT'")
    m = r.expect(r"0\s+DELTA =(.*)", "the DELTA = deflection list")
    defl = _number_list(r, m.group(1), "DELTA")
    r.expect(r"\s+ALPHA", "'ALPHA'")
    names = tuple(f"{d:g}" for d in defl)
    case.tables["dcdi"] = _read_table(r, "ALPHA", names, col_axis=defl)


def _parse_trim(r: _Reader, case: Case) -> None:
    r.expect(r"0-+UNTRIMMED-+HORIZONTAL STABILIZER COEFFICIENTS-+AT TRIM INCIDENCE-+",
             "'UNTRIMMED ... AT TRIM INCIDENCE'")
    r.expect_header(_TRIM_HEADER, "trim")
    case.tables["tail"] = _read_table(r, "ALPHA", _TRIM_NAMES)
    r.expect(r"0\s+WING-BODY-TAIL COEFFICIENTS AT TRIM INCIDENCE",
             "'WING-BODY-TAIL COEFFICIENTS AT TRIM INCIDENCE'")
    r.expect_header(("ALPHA", "CD", "CL"), "wing-body-tail trim")
    case.tables["wbt"] = _read_table(r, "ALPHA", ("CD", "CL"))
    # Optionally DATCOM prints the level-flight trim point: alpha, CD, CL.
    r.skip_blank()
    if not r.at_end():
        toks = r.peek()[1:].split()
        if r.peek().startswith("0") and len(toks) == 3 and all(_is_number(t) for t in toks):
            case.extra["level_flight_trim"] = tuple(float(t) for t in toks)
            r.i += 1


_FC_HEADER = (
    r" -+\s+FLIGHT CONDITIONS\s+-+\s+-+\s+REFERENCE DIMENSIONS\s+-+",
    r"\s+MACH\s+ALTITUDE\s+VELOCITY\s+PRESSURE\s+TEMPERATURE\s+REYNOLDS\s+REF\.\s+"
    r"REFERENCE LENGTH\s+MOMENT REF\. CENTER",
    r"\s+NUMBER\s+NUMBER\s+AREA\s+LONG\.\s+LAT\.\s+HORIZ\s+VERT",
    r"\s+M\s+M/SEC\s+N/ M\*\*2\s+DEG K\s+1/ M\s+M\*\*2\s+M\s+M\s+M\s+M",
)


def _parse_page(r: _Reader) -> Case:
    start = r.i
    r.i += 1  # the '1 ... AUTOMATED STABILITY ...' line
    title = r.next().strip()
    config = r.next().strip()
    if title == _TITLE_STATIC and config in _AIRFRAME_CONFIGS:
        kind = "static"
    elif title == _TITLE_DYNAMIC and config in _AIRFRAME_CONFIGS:
        kind = "dynamic"
    elif title == _TITLE_HIGHLIFT and config in _HIGHLIFT_CONFIGS:
        kind = _HIGHLIFT_CONFIGS[config]
    else:
        raise r.error(f"unknown DATCOM page type {title!r} / {config!r}", start + 1)
    # The CASEID line is printed on most pages but not on the trim page.
    caseid = ""
    while "FLIGHT CONDITIONS" not in r.peek():
        line = r.next()
        if line.strip():
            if caseid or r.i - start > 5:
                raise r.error("expected the FLIGHT CONDITIONS header", r.i - 1)
            caseid = line.strip()
    for pattern in _FC_HEADER:
        line = r.next().rstrip()
        if re.fullmatch(pattern, line) is None:
            raise r.error(f"malformed flight-condition header {line.strip()[:60]!r}", r.i - 1)
    fc = r.next()
    toks = fc[1:].split()
    if not fc.startswith("0") or len(toks) != 11 or not all(_is_number(t) for t in toks):
        raise r.error(f"malformed flight-condition row {fc.strip()[:60]!r}", r.i - 1)
    case = Case(
        kind=kind,
        mach=float(toks[0]),
        alt_m=float(toks[1]),
        velocity_mps=float(toks[2]),
        caseid=caseid,
        configuration=config,
        path=r.path,
        line=start + 1,
    )
    {
        "static": _parse_static,
        "dynamic": _parse_dynamic,
        "diff_elevon": _parse_diff_elevon,
        "sym_elevon": _parse_flap,
        "split_flap": _parse_flap,
        "trim": _parse_trim,
    }[kind](r, case)
    _check_trailer(r)
    return case


def parse_text(text: str, path: str | Path = "<string>") -> list[Case]:
    """Parse the text of one DATCOM output file.

    Parameters
    ----------
    text : str
        Whole file contents.
    path : str or Path
        Name used in error messages and stored in each case.

    Returns
    -------
    list of Case
        Every data page in file order.

    Raises
    ------
    DatcomParseError
        On anything unrecognised in a data page, or a file that does not end
        with DATCOM's ``END OF JOB`` line (truncated output).
    """
    lines = text.splitlines()
    r = _Reader(lines, str(path))
    cases: list[Case] = []
    last = len(lines) - 1
    while last >= 0 and not lines[last].strip():
        last -= 1
    if last < 0:
        raise DatcomParseError(path, 1, "empty file")
    while not r.at_end():
        line = lines[r.i]
        if line.startswith("1"):
            body = line[1:].strip()
            if body.startswith(_PAGE_START):
                cases.append(_parse_page(r))
                continue
            if body not in _NON_DATA_PAGES:
                raise r.error(f"unknown DATCOM page {body[:60]!r}")
        r.i += 1
    if lines[last].rstrip() != _END_OF_JOB:
        raise DatcomParseError(path, last + 1,
                               "file does not end with DATCOM's 'END OF JOB' (truncated?)")
    return cases


def parse_file(path: str | Path) -> list[Case]:
    """Parse one DATCOM output file.

    Parameters
    ----------
    path : str or Path
        The ``.out`` file.

    Returns
    -------
    list of Case
        Every data page in file order; see :class:`Case`.

    Raises
    ------
    DatcomParseError
        See :func:`parse_text`.
    """
    p = Path(path)
    # latin-1 never fails to decode, so a stray byte surfaces as a parse
    # error with a line number rather than a UnicodeDecodeError.
    return parse_text(p.read_text(encoding="latin-1"), p)
