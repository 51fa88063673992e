"""Reading and writing the contract's CSV and JSON files, safely.

Rules (``INTERFACES.md``, "Common rules"): UTF-8, comma-separated, one header row,
``#`` comment lines allowed before the header, columns found by name (order free,
unknown columns ignored), numbers as plain decimals.  Output CSV carries at least
9 significant digits (we write 12).  Every file is written to a temporary name in
the same directory and renamed, so a failed command never leaves a partial file.

Every problem is raised as :class:`core.io.errors.InputError` naming the file and,
where it applies, the line.

Length (over 400 lines): the contract's one reader and one writer of every text format
(CSV tables, JSON records) with all their checks; splitting would part each reader from
the checks it shares with the others.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import numpy as np

from core.io.errors import InputError

#: significant digits written for floats in CSV and JSON output
DIGITS = 12
#: what is stripped around a cell (not Unicode spaces: '\u00a01' is no plain decimal)
_ASCII_SPACE = " \t\r\n\f\v"

_UMASK = os.umask(0)
os.umask(_UMASK)


# --------------------------------------------------------------------------- writing
def output_parent(path: str | os.PathLike, file: bool = False) -> Path:
    """The existing directory that ``path`` (a file or directory to write) goes in; bad
    input naming ``path`` when that directory does not exist (outputs never create their
    parents: a typo in a path must not scatter directories), or with ``file`` when
    ``path`` is an existing directory."""
    path = Path(path)
    if file and path.is_dir():
        raise InputError("is an existing directory; give the name of a file to write",
                         str(path))
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(f"output directory {str(directory)!r} does not exist; create it first",
                         str(path))
    return directory


def output_subdir(path: str | os.PathLike, what: str) -> Path:
    """The output directory ``path`` for several files, made if needed inside an existing
    directory; InputError when ``path`` is a file (``what``: the alternative to name)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"exists and is not a directory; {what}", str(path))
    output_parent(path)
    path.mkdir(exist_ok=True)
    return path


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[io.IOBase]:
    """Open a temporary file beside ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    directory = output_parent(path, file=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)   # mkstemp makes 0600; outputs get the usual mode
        if "b" not in mode:
            kwargs.setdefault("encoding", "utf-8")
            kwargs.setdefault("newline", "")
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def format_number(x: Any) -> str:
    """Format one value for CSV: integers as integers, floats with 12 significant digits."""
    if isinstance(x, (bool, np.bool_)):
        return str(int(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        return f"{float(x):.{DIGITS}g}"
    return str(x)


def write_table(path: str | os.PathLike, columns: Mapping[str, Sequence[Any]],
                comments: Iterable[str] = ()) -> None:
    """Write a CSV whose columns are given in order by ``columns`` (name → values).

    All columns must have the same length.  ``comments`` become ``# ...`` lines
    before the header.
    """
    names = list(columns)
    cols = [np.asarray(columns[n]) for n in names]
    lengths = {len(c) for c in cols}
    if len(lengths) > 1:
        raise ValueError(f"columns of unequal length: {dict(zip(names, map(len, cols)))}")
    n = lengths.pop() if lengths else 0
    with atomic_write(path) as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(",".join(names) + "\n")
        # Vectorised formatting: one str() pass per column, then join rows.
        text_cols = []
        for c in cols:
            if c.dtype.kind == "f":
                text_cols.append(np.char.mod(f"%.{DIGITS}g", c))
            elif c.dtype.kind in "iub":
                text_cols.append(c.astype(np.int64).astype(str))
            else:
                text_cols.append(c.astype(str))
        if n:
            rows = text_cols[0].astype(object)
            for tc in text_cols[1:]:
                rows = rows + "," + tc.astype(object)
            fh.write("\n".join(rows.tolist()) + "\n")


def jsonable(obj: Any) -> Any:
    """Turn numpy values, tuples, paths and records (``as_dict()``) into plain JSON
    values; non-finite floats become ``None``."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "as_dict"):
        return jsonable(obj.as_dict())
    return obj


def write_json(path: str | os.PathLike, obj: Mapping[str, Any]) -> None:
    """Write one JSON object atomically (numpy arrays become nested lists)."""
    text = json.dumps(jsonable(obj), indent=2, allow_nan=False)
    with atomic_write(path) as fh:
        fh.write(text + "\n")


# --------------------------------------------------------------------------- reading
@dataclass
class Table:
    """A CSV read by :func:`read_table`.

    ``columns`` maps header name → numpy array (float64 for numeric columns, str
    otherwise); ``lines`` holds the 1-based file line of every row, so callers can
    point at the offending line in an error.
    """

    path: str
    columns: dict[str, np.ndarray]
    lines: np.ndarray
    header: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.lines)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def error(self, message: str, row: int | None = None) -> InputError:
        """An :class:`InputError` located at data row ``row`` (0-based) of this table."""
        line = None if row is None else int(self.lines[row])
        return InputError(message, self.path, line)


def read_text(path: str | os.PathLike) -> str:
    """A whole UTF-8 text file (BOM allowed); missing, directory or undecodable is an
    :class:`InputError` naming the file."""
    p = Path(path)
    if not p.exists():
        raise InputError("file not found; give the path of an existing file", str(path))
    if p.is_dir():
        raise InputError("is a directory; a file is needed", str(path))
    try:
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start}); save the file as UTF-8",
                         str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read file ({exc.strerror})", str(path)) from None


def read_table(path: str | os.PathLike, required: Sequence[str],
               numeric: Sequence[str] | None = None, optional: Sequence[str] = (),
               min_rows: int = 1, integer: Sequence[str] = ()) -> Table:
    """Read a contract CSV.

    Parameters
    ----------
    required:
        Column names that must be present.
    numeric:
        Columns (required or optional) parsed as finite float64; defaults to all of
        ``required``.  A cell that is empty, not a number, NaN or infinite is an
        error at its line.
    optional:
        Columns read when present (numeric if listed in ``numeric``).
    integer:
        Numeric columns whose values must be whole numbers (frame numbers, ids).
    min_rows:
        Fewer data rows than this is an error.
    """
    spath = str(path)
    text = read_text(path)
    numeric = list(required if numeric is None else numeric)
    raw_lines = text.splitlines()
    # skip comment lines and blank lines before the header
    start = 0
    while start < len(raw_lines) and (raw_lines[start].lstrip().startswith("#")
                                      or not raw_lines[start].strip()):
        start += 1
    if start >= len(raw_lines):
        raise InputError(f"empty file; a CSV with header {','.join(required)} is needed", spath)
    reader = csv.reader(raw_lines[start:])
    header = [h.strip() for h in next(reader)]
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        raise InputError(f"duplicate column {dup[0]!r} in the header", spath, start + 1)
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(
            f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"the header must name {','.join(required)} (found {','.join(header)})",
            spath, start + 1)
    wanted = [c for c in list(required) + list(optional) if c in header]
    idx = {c: header.index(c) for c in wanted}
    cells: dict[str, list[str]] = {c: [] for c in wanted}
    lines: list[int] = []
    fast = _fast_cells(raw_lines, start, idx, numeric)
    if fast is not None:
        cells, lines = fast
        reader = iter(())
    for offset, row in enumerate(reader, start=start + 2):
        if not row or all(not x.strip() for x in row):
            continue
        if row[0].lstrip().startswith("#"):
            continue
        if len(row) > len(header):
            raise InputError(f"row has {len(row)} fields, the header has {len(header)}; one "
                             "value per column is needed (decimals with a point, not a comma)",
                             spath, offset)
        if len(row) < len(header):
            need = max(idx.values()) + 1
            if len(row) < need:
                raise InputError(f"row has {len(row)} fields, the header has {len(header)}",
                                 spath, offset)
        for c, i in idx.items():
            cells[c].append(row[i].strip(_ASCII_SPACE) if i < len(row) else "")
        lines.append(offset)
    if len(lines) < min_rows:
        raise InputError(f"{len(lines)} data rows; at least {min_rows} needed", spath)
    columns: dict[str, np.ndarray] = {}
    for c in wanted:
        values = cells[c]
        if c in numeric:
            if isinstance(values, list):
                _plain_decimals(values, c, spath, lines)
            try:  # fast path; on failure the loop below finds the offending line
                arr = np.asarray(values, dtype=float)
                ok = bool(np.all(np.isfinite(arr)))
            except ValueError:
                ok = False
            if not ok:
                arr = np.empty(len(values))
            for k, s in ([] if ok else enumerate(values)):
                try:
                    v = float(s)
                except ValueError:
                    what = "empty" if not s else f"not a number ({s!r})"
                    raise InputError(f"column {c} is {what}; a decimal number is needed",
                                     spath, lines[k]) from None
                if not math.isfinite(v):
                    raise InputError(f"column {c} is {s}; a finite number is needed",
                                     spath, lines[k])
                arr[k] = v
            if c in integer:
                bad = np.flatnonzero(arr != np.round(arr))
                if bad.size:
                    raise InputError(f"column {c} is {values[bad[0]]}; a whole number is needed",
                                     spath, lines[bad[0]])
            columns[c] = arr
        else:
            arr = np.array(values, dtype=str) if len(values) else np.array([], dtype=str)
            empty = np.flatnonzero(arr == "") if c in required else np.array([], int)
            if empty.size:
                raise InputError(f"column {c} is empty; a value is needed", spath,
                                 lines[empty[0]])
            columns[c] = arr
    return Table(spath, columns, np.asarray(lines, dtype=np.int64), header)


def _plain_decimals(values: list[str], column: str, path: str, lines) -> None:
    """Numbers in files are plain ASCII decimals: Python's ``float`` also takes other
    scripts' digits (``'١٢'`` → 12.0) and digit separators (``'1_000'``)."""
    joined = "".join(values)
    if joined.isascii() and "_" not in joined:
        return
    for k, s in enumerate(values):
        if not s.isascii() or "_" in s:
            raise InputError(f"column {column} is {s!r}, not a plain decimal number; ASCII "
                             "digits such as 12.5 or -1e-3 are needed", path, lines[k])


def _fast_cells(raw_lines: list[str], start: int, idx: dict[str, int], numeric):
    """The cells of a plain CSV body in C (``np.loadtxt``), or ``None`` when the body
    has anything the general reader must handle (quotes, comments, blank lines, a
    bad cell: that reader then names the line)."""
    body = raw_lines[start + 1:]
    while body and not body[-1].strip():
        body = body[:-1]
    if not body:
        return None
    text = "\n".join(body)
    if '"' in text or "#" in text or "\n\n" in text or "\r" in text:
        return None
    if not text.isascii() or "_" in text:
        return None      # float() takes '١٢' and '1_000': the general reader refuses them
    n = len(body)
    ncols = len(raw_lines[start].split(","))
    if np.any(np.char.count(np.array(body), ",") != ncols - 1):
        return None      # short or long rows: the general reader checks them
    cells: dict[str, np.ndarray] = {}
    try:
        num = [c for c in idx if c in numeric]
        if num:
            a = np.loadtxt(io.StringIO(text), dtype=float, delimiter=",", comments=None,
                           usecols=[idx[c] for c in num], ndmin=2)
            if a.shape[0] != n:
                return None
            for k, c in enumerate(num):
                cells[c] = a[:, k]
        for c in idx:
            if c not in numeric:
                v = np.loadtxt(io.StringIO(text), dtype=str, delimiter=",", comments=None,
                               usecols=[idx[c]], ndmin=1)
                if len(v) != n:
                    return None
                cells[c] = np.char.strip(v)
    except ValueError:
        return None
    return cells, np.arange(start + 2, start + 2 + n)


def read_json(path: str | os.PathLike) -> dict[str, Any]:
    """Read one JSON object; errors name the file and line."""
    spath = str(path)
    text = read_text(path)
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON ({exc.msg})", spath, exc.lineno) from None
    except RecursionError:
        raise InputError("JSON nested too deeply to be a posemeter file; one object of "
                         "a few levels is needed", spath) from None
    if not isinstance(obj, dict):
        raise InputError("the file must hold one JSON object {...}", spath)
    return obj


def json_get(obj: Mapping[str, Any], key: str, file: str, kind: str = "any",
             shape: tuple[int, ...] | None = None, where: str = "") -> Any:
    """Fetch ``obj[key]`` and check its type.

    ``kind`` is ``"number"`` (finite float), ``"array"`` (finite float array, of
    ``shape`` if given), ``"object"``, ``"string"``, ``"list"`` or ``"any"``.
    ``where`` names the enclosing object in the error message (``cameras.left``).
    """
    label = f"{where}.{key}" if where else key
    if not isinstance(obj, Mapping) or key not in obj:
        raise InputError(f"missing key {label!r}", file)
    v = obj[key]
    if kind == "number":
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{label!r} must be a finite number, got {v!r}", file)
        return float(v)
    if kind == "array":
        try:
            a = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{label!r} must be a numeric array, got {v!r}", file) from None
        if shape is not None and a.shape != shape:
            raise InputError(f"{label!r} must have shape {list(shape)}, got {list(a.shape)}", file)
        if not np.all(np.isfinite(a)):
            raise InputError(f"{label!r} holds NaN or infinite values", file)
        return a
    if kind == "object" and not isinstance(v, Mapping):
        raise InputError(f"{label!r} must be a JSON object", file)
    if kind == "string" and not isinstance(v, str):
        raise InputError(f"{label!r} must be a string", file)
    if kind == "list" and not isinstance(v, list):
        raise InputError(f"{label!r} must be a list", file)
    return v
