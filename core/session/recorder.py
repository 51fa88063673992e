"""Streaming session recorder: append while acquiring, survive ``kill -9``.

How it stays readable after a hard kill (``PITFALLS.md``, HDF5): no SWMR; every
series is an extendable chunked dataset; :meth:`SessionRecorder.append` only queues
rows in memory, and a timer thread writes the queued rows and calls ``flush()``
every ``flush_interval`` seconds (under one lock, so a flush never sees half of a
group).  The file on disk is therefore always the state of the last flush, and a
kill loses at most one flush interval.  The ``end/`` group is written last, by
:meth:`SessionRecorder.close`: a file without it is an interrupted session.

Filters and chunk writes, chosen so that a kill never damages flushed rows (found by
killing recordings at random moments, 59 times): wide integer rows (raw lines,
images; ≥ 256 values) are compressed (shuffle + deflate, the chunks made by
:mod:`core.session.chunks` outside the GIL and written directly) and checksummed (the
deflate stream's Adler-32; Fletcher-32 with the ``lzf`` and ``gzip`` options), so a
corrupted chunk is reported by the reader instead of read as wrong numbers; such a
chunk is written exactly once, whole (the rows of a partly filled chunk stay queued
until it fills, or until close), because rewriting a compressed chunk changes its
size and a kill before the next flush would leave the index pointing at the old
size.  Narrow per-sample columns have no filter: HDF5 rewrites their last chunk in
place, so flushed rows stay valid.  A kill therefore loses the rows since the last
flush plus, in groups with raw lines, less than one chunk (256 lines of 2048 px).

Length (over 400 lines): one class, the crash-safe writer of the session layout; its
flush, chunking and close logic only make sense together.
"""

from __future__ import annotations

import contextlib
import os
import threading
import uuid as _uuid
from typing import Any, Mapping

import h5py
import numpy as np

import core
from core.session import layout as L
from core.session.chunks import deflate_shuffled
from core.session.writing import (
    TEXT,
    as_column,
    default_provenance,
    link_default_plots,
    utc_now,
    write_text,
)

#: rows of at least this many values (raw lines, images) are compressed and checksummed
WIDE_ROW_VALUES = 256
#: the recorder's threads run this much nicer than the rest of the process
BACKGROUND_NICE = 10
#: seconds between timed flushes: what a kill loses at most, and the size of the
#: compression bursts (at 1 s, 0.25 s of CPU compressing a second of raw lines at once
#: made the live path's latency tail on a 2-core machine: p99 155–256 ms recording, 142–150
#: ms at 0.25 s; issue 13)
FLUSH_INTERVAL_S = 0.25


def background_priority(niceness: int = BACKGROUND_NICE) -> bool:
    """Lower the calling thread's CPU priority by ``niceness`` (Linux: per-thread nice;
    elsewhere nothing).  True when it was lowered.

    For the recorder's threads: they have seconds of buffer (the flush interval, the
    sink's queue), the live path has milliseconds.  Compressing a second of raw lines
    (33 MB at the simulated rig's rate, ≈ 0.25 s of CPU) at the flush used to compete
    on equal terms with the pipelines on a 2-core machine (issue 13)."""
    try:
        tid = threading.get_native_id()
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, now + int(niceness)))
        return True
    except (AttributeError, OSError):
        return False


def checked_columns(section: str, group: str, columns: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The columns of one append to ``section/group`` as arrays (:func:`as_column`),
    checked: a known section, at least one column, every column of the same length."""
    if section not in L.SERIES_SECTIONS:
        raise ValueError(f"section must be one of {L.SERIES_SECTIONS}, got {section!r}")
    cols = {str(k): as_column(v, k) for k, v in columns.items()}
    if not cols:
        raise ValueError("append needs at least one column")
    lengths = {len(a) for a in cols.values()}
    if len(lengths) != 1:
        raise ValueError(f"columns of {section}/{group} differ in length: "
                         f"{ {k: len(a) for k, a in cols.items()} }")
    return cols


def column_spec(cols: Mapping[str, np.ndarray]) -> dict[str, tuple[str, tuple]]:
    """What later appends to a group must match: column name → (``"str"`` or ``"num"``,
    row shape)."""
    return {n: ("str" if a.dtype.kind == "U" else "num", a.shape[1:]) for n, a in cols.items()}


def matches_spec(section: str, group: str, cols: Mapping[str, np.ndarray],
                 spec: Mapping[str, tuple[str, tuple]]) -> None:
    """Raise ``ValueError`` unless ``cols`` has the group's columns (:func:`column_spec`
    of its first append) with the same row shapes and kinds."""
    if set(spec) != set(cols):
        raise ValueError(f"{section}/{group} was created with columns {sorted(spec)}, "
                         f"this append gives {sorted(cols)}")
    for k, a in cols.items():
        kind, tail = spec[k]
        if a.shape[1:] != tail or (kind == "str") != (a.dtype.kind == "U"):
            raise ValueError(f"{section}/{group}/{k}: rows of shape {a.shape[1:]} "
                             f"({a.dtype}) do not match the dataset's {tail} ({kind})")


def _write_chunks(ds: h5py.Dataset, start: int, rows: np.ndarray, chunk_rows: int) -> None:
    """Write ``rows`` into ``ds`` from row ``start`` (a chunk boundary) as whole chunks
    made by :func:`core.session.chunks.deflate_shuffled` (the last one padded with zeros
    when the rows end inside it, as at close: HDF5 keeps edge chunks whole)."""
    if start % chunk_rows:
        raise RuntimeError(f"{ds.name}: a direct chunk write must start on a chunk "
                           f"boundary, not at row {start}")
    if not np.can_cast(rows.dtype, ds.dtype, "safe"):
        ds[start:start + len(rows)] = rows          # HDF5's conversion and filters
        return
    tail = (0,) * (rows.ndim - 1)
    for r0 in range(0, len(rows), chunk_rows):
        part = rows[r0:r0 + chunk_rows]
        if len(part) < chunk_rows:
            full = np.zeros((chunk_rows,) + part.shape[1:], ds.dtype)
            full[:len(part)] = part
            part = full
        ds.id.write_direct_chunk((start + r0,) + tail,
                                 deflate_shuffled(np.asarray(part, dtype=ds.dtype)))


class ClosesWithStatus:
    """``with`` for a recorder (this one, or its process): the block's end closes the
    session ``success``, Ctrl-C ``aborted``, any other exception ``failed`` with it as
    the note."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close("success")
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("aborted")
        else:
            self.close("failed", note=f"{exc_type.__name__}: {exc}")


class SessionRecorder(ClosesWithStatus):
    """Write one session file while it is being measured.

    >>> rec = SessionRecorder("run.h5", "far", config=rig, calibrations={"rig": rig_json})
    >>> rec.append("streams", "line_1L", {"t": t, "frame": n, "signal": lines})
    >>> rec.append("results", "pose", {"t": t, "X": x, "Y": y, "Z": z})
    >>> rec.close("success")

    Parameters
    ----------
    path:
        The file; it must not exist unless ``overwrite``.
    kind:
        Session kind (``beams``, ``far``, ``near``, ``segmented``, ...): selects the
        replay pipeline.
    config, calibrations:
        The rig configuration and every calibration record used (full JSON-able
        dicts, stored as JSON text datasets).
    provenance:
        Extra provenance (``operator_note``, ``derived_from``, ...), merged over
        :func:`default_provenance`.
    units:
        Units by ``"section/group/name"``, ``"group/name"`` or ``"name"``;
        :data:`layout.DEFAULT_UNITS` fills in the usual names.
    flush_interval:
        Seconds between timed flushes (``None``: flush only on :meth:`flush`/close);
        :data:`FLUSH_INTERVAL_S` by default.
    compression:
        ``"auto"``: shuffle + deflate for integer rows of ≥ 256 values (raw lines,
        images), made by :func:`core.session.chunks.deflate_shuffled` (ratio ≈ 2 on raw
        lines at ≈ 2 ms per MB, a third of LZF's cost, the GIL released; readable by
        every HDF5 tool), nothing on per-sample columns (noisy floats do not compress);
        ``"lzf"`` (+ shuffle, Fletcher-32) or ``"gzip"`` (level 1 + shuffle + Fletcher-32:
        ratio ≈ 2.6 but ≈ 13 ms per MB) by HDF5's own filters on every numeric row of ≥
        256 values; ``None``: no filter at all.  See ``docs/benchmarks.md``.
    background_nice:
        How much nicer than the caller the flush thread runs (:func:`background_priority`;
        0 in :class:`~core.session.recorder_process.RecorderProcess`'s child, which is
        lowered as a whole).
    """

    def __init__(self, path: str | os.PathLike, kind: str, *, config: Mapping | None = None,
                 calibrations: Mapping[str, Mapping] | None = None,
                 provenance: Mapping[str, Any] | None = None, title: str = "",
                 units: Mapping[str, str] | None = None, flush_interval: float | None = FLUSH_INTERVAL_S,
                 compression: str | None = "auto", chunk_bytes: int = 1 << 20,
                 max_pending_bytes: int = 64 << 20, overwrite: bool = False,
                 session_uuid: str | None = None, background_nice: int = BACKGROUND_NICE):
        if compression not in ("auto", "lzf", "gzip", None):
            raise ValueError(f"compression must be 'auto', 'lzf', 'gzip' or None, got "
                             f"{compression!r}")
        self.path = str(path)
        self.kind = str(kind)
        self.uuid = session_uuid or str(_uuid.uuid4())
        self.units = dict(units or {})
        self.compression = compression
        self.chunk_bytes = int(chunk_bytes)
        self.max_pending_bytes = int(max_pending_bytes)
        self.flush_interval = flush_interval
        self.background_nice = int(background_nice)
        self._lock = threading.RLock()
        self._pending: dict[tuple[str, str], list[dict[str, np.ndarray]]] = {}
        self._pending_bytes = 0
        self._columns: dict[tuple[str, str], dict[str, tuple]] = {}
        self._hold: dict[tuple[str, str], int] = {}     # rows per whole-chunk write, 0: none
        self._direct: dict[tuple[str, str], set[str]] = {}   # datasets written by chunks.py
        self._statistics: Mapping | None = None
        self._error: BaseException | None = None
        self._closed = False
        self.flush_count = 0

        self._f = h5py.File(self.path, "w" if overwrite else "w-", track_order=True)
        try:
            self._write_header(config, calibrations, provenance, title)
        except BaseException:
            # a header that cannot be written (e.g. a config that is not JSON-able) leaves no file
            self._f.close()
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            raise

        self._stop = threading.Event()
        self._timer = None
        if flush_interval is not None:
            self._timer = threading.Thread(target=self._timer_loop, name="session-flush",
                                           daemon=True)
            self._timer.start()

    def _write_header(self, config, calibrations, provenance, title) -> None:
        """Root and entry attributes, identity, config, calibrations, provenance; flushed."""
        f = self._f
        f.attrs["NX_class"] = "NXroot"
        f.attrs["default"] = L.ENTRY
        f.attrs["creator"] = f"posemeter {core.__version__}"
        f.attrs["file_time"] = utc_now()
        f.attrs["posemeter_format"] = L.FORMAT_NAME
        f.attrs["posemeter_format_version"] = L.FORMAT_VERSION
        e = f.create_group(L.ENTRY, track_order=True)
        self._entry = e
        e.attrs["NX_class"] = "NXentry"
        self.start_time = utc_now()
        write_text(e, "definition", L.FORMAT_NAME, version=L.FORMAT_VERSION)
        write_text(e, "format_version", L.FORMAT_VERSION)
        write_text(e, "uuid", self.uuid)
        write_text(e, "kind", self.kind)
        write_text(e, "title", title or f"posemeter {self.kind} session")
        write_text(e, "start_time", self.start_time)
        write_text(e, "config", L.dumps(config or {}), content_type="application/json")
        cal = e.create_group("calibrations", track_order=True)
        cal.attrs["NX_class"] = "NXcollection"
        for name, record in (calibrations or {}).items():
            self.add_calibration(name, record)
        prov = {**default_provenance(), **{k: v for k, v in (provenance or {}).items()}}
        pg = e.create_group("provenance", track_order=True)
        pg.attrs["NX_class"] = "NXcollection"
        for k, v in prov.items():
            write_text(pg, k, v if isinstance(v, str) else L.dumps(v))
        f.flush()

    # ------------------------------------------------------------------ metadata
    def add_calibration(self, name: str, record: Mapping) -> None:
        """Store a full calibration record (JSON text dataset ``calibrations/<name>``)."""
        with self._lock:
            write_text(self._entry["calibrations"], str(name), L.dumps(record),
                       content_type="application/json")

    def set_statistics(self, statistics: Mapping) -> None:
        """The error statistics to store at close (else computed from results and reference)."""
        self._statistics = statistics

    # ------------------------------------------------------------------ series
    def append(self, section: str, group: str, columns: Mapping[str, Any],
               units: Mapping[str, str] | None = None, description: str | None = None,
               record_every: int | None = None) -> None:
        """Queue rows for ``section/group`` (all columns the same length; first axis = samples).

        The first append to a group creates its datasets (so later appends must give
        the same columns with the same trailing shapes).  Rows reach the disk at the
        next flush.  ``description`` (first append only): one line saying what the
        group is ("turntable read-out, table → body"), shown by viewers and reports.
        ``record_every`` (first append only, streams): only every K-th device frame is
        recorded (frames whose counter is a multiple of K) — a thinned stream, whose
        counter steps of K are by design, not losses (the group attribute
        ``record_every``; ``posemeter report`` says "thinned").
        """
        self._raise_background_error()
        if self._closed:
            raise RuntimeError("session recorder is closed")
        cols = checked_columns(section, group, columns)
        key = (section, str(group))
        with self._lock:
            if key not in self._columns:
                self._create_group(section, str(group), cols, units)
                if description:
                    self._entry[section][str(group)].attrs["description"] = str(description)
                if record_every is not None and int(record_every) > 1:
                    self._entry[section][str(group)].attrs["record_every"] = int(record_every)
            matches_spec(section, group, cols, self._columns[key])
            self._pending.setdefault(key, []).append(cols)
            self._pending_bytes += sum(a.nbytes for a in cols.values())
            if self._pending_bytes > self.max_pending_bytes:
                self._write_pending()

    def _create_group(self, section: str, group: str, cols: Mapping[str, np.ndarray],
                      units: Mapping[str, str] | None) -> None:
        e = self._entry
        allunits = {**self.units, **(units or {})}
        names = list(cols)
        axis = L.axis_name(names)
        order = [axis] + [n for n in names if n != axis]
        # every column's units first: a refused group leaves nothing behind
        col_units = {n: L.resolve_units(section, group, n, allunits) for n in order}
        sec = e.require_group(section)
        if "NX_class" not in sec.attrs:
            sec.attrs["NX_class"] = "NXcollection"
        g = sec.create_group(group, track_order=True)
        g.attrs["NX_class"] = "NXdata"
        spec = column_spec({n: cols[n] for n in order})   # the axis first
        # Wide numeric rows (raw lines, images) are compressed and checksummed; to survive a
        # kill such a chunk is written once, whole (see _write_pending), so all wide
        # datasets of a group share one chunk length.  Narrow per-sample columns carry no
        # filter: their partly filled last chunk is rewritten in place at every flush, which
        # HDF5 does without moving it, so a kill between flushes cannot tear flushed rows.
        wide = {n for n in order if cols[n].dtype.kind != "U"
                and int(np.prod(cols[n].shape[1:], dtype=np.int64)) >= WIDE_ROW_VALUES
                and (self.compression in ("lzf", "gzip")
                     or (self.compression == "auto" and cols[n].dtype.kind in "iub"))}
        wide_rows = min((int(np.clip(self.chunk_bytes // max(1, int(np.prod(
            cols[n].shape[1:], dtype=np.int64)) * cols[n].itemsize), 1, 4096)) for n in wide),
            default=0)
        direct: set[str] = set()
        for name in order:
            a = cols[name]
            u = col_units[name]
            tail = a.shape[1:]
            is_str = a.dtype.kind == "U"
            dtype = TEXT if is_str else a.dtype
            kw: dict[str, Any] = {}
            if name in wide:
                rows = wide_rows
                if self.compression == "auto":
                    # the filters every HDF5 reader has; the chunks are made by
                    # core.session.chunks (fast, GIL released) and written directly, and
                    # the deflate stream's Adler-32 is their checksum
                    kw = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
                    direct.add(name)
                elif self.compression == "gzip":
                    kw = {"compression": "gzip", "compression_opts": 1, "shuffle": True,
                          "fletcher32": True}
                else:  # lzf
                    kw = {"compression": "lzf", "shuffle": True, "fletcher32": True}
            else:
                row_bytes = max(1, int(np.prod(tail, dtype=np.int64)) * (8 if is_str else a.itemsize))
                rows = int(np.clip(self.chunk_bytes // row_bytes, 1, 4096))
            ds = g.create_dataset(name, shape=(0,) + tail, maxshape=(None,) + tail,
                                  chunks=(rows,) + tail, dtype=dtype, **kw)
            ds.attrs["units"] = u
        self._hold[(section, group)] = wide_rows if wide else 0
        self._direct[(section, group)] = direct
        numeric = [n for n in order[1:] if spec[n][0] == "num"]
        # the plotted signal: the widest measured quantity (raw lines over peaks), not a counter
        measured = [n for n in numeric if n not in L.BOOKKEEPING] or numeric
        width = {n: int(np.prod(spec[n][1], dtype=np.int64)) for n in measured}
        signal = max(measured, key=lambda n: width[n]) if measured else order[0]
        g.attrs["signal"] = signal
        ndim = 1 + len(spec[signal][1])
        g.attrs["axes"] = [axis] + ["."] * (ndim - 1)
        g.attrs[f"{axis}_indices"] = 0
        aux = [n for n in measured if n != signal and spec[n][1] == spec[signal][1]]
        if aux:
            g.attrs["auxiliary_signals"] = aux
        self._columns[(section, group)] = spec
        link_default_plots(self._entry, section, group, order, spec)

    # ------------------------------------------------------------------ flushing
    def _write_pending(self, final: bool = False) -> None:
        """Write queued rows.  Groups with compressed (wide) datasets write whole chunks
        only, keeping the rest queued until the chunk fills or ``final``."""
        for key, batches in list(self._pending.items()):
            if not batches:
                continue
            section, group = key
            g = self._entry[section][group]
            names = list(self._columns[key])
            n_pend = sum(len(b[names[0]]) for b in batches)
            on_disk = g[names[0]].shape[0]
            hold = self._hold.get(key, 0)
            direct = self._direct.get(key, ())
            end = on_disk + n_pend if (final or not hold) else (on_disk + n_pend) // hold * hold
            k = end - on_disk
            if k <= 0:
                continue
            rest = {}
            for name in names:
                parts = [b[name] for b in batches]
                data = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=0)
                ds = g[name]
                ds.resize(end, axis=0)
                chunk = data[:k]
                if name in direct:
                    _write_chunks(ds, on_disk, chunk, hold)
                else:
                    ds[on_disk:end] = chunk.astype(object) if chunk.dtype.kind == "U" else chunk
                if k < len(data):
                    rest[name] = data[k:]
            self._pending[key] = [rest] if rest else []
        self._pending_bytes = sum(a.nbytes for bs in self._pending.values() for b in bs
                                  for a in b.values())

    def flush(self) -> None:
        """Write every queued row and flush the file to disk."""
        with self._lock:
            if self._closed:
                return
            self._write_pending()
            self._f.flush()
            self.flush_count += 1

    def _timer_loop(self) -> None:
        if self.background_nice:
            background_priority(self.background_nice)
        while not self._stop.wait(self.flush_interval):
            try:
                self.flush()
            except BaseException as exc:  # reported to the acquiring thread
                self._error = exc
                return

    def _raise_background_error(self) -> None:
        if self._error is not None:
            exc, self._error = self._error, None
            raise RuntimeError(f"session flush failed: {exc}") from exc

    # ------------------------------------------------------------------ closing
    def n_samples(self) -> dict[str, int]:
        """Rows on disk per ``section/group`` (after a flush)."""
        with self._lock:
            return {f"{s}/{g}": int(self._entry[s][g][L.axis_name(spec)].shape[0])
                    for (s, g), spec in self._columns.items()}

    def close(self, status: str = "success", note: str | None = None,
              statistics: Mapping | None = None) -> None:
        """Write the queued rows, the statistics and finally the end marker; close the file.

        ``status`` is ``success``, ``aborted`` (stopped by the operator) or ``failed``;
        ``note`` (why it failed, what the operator said) is stored as ``end/message``.
        Statistics: ``statistics`` if given, else :meth:`set_statistics`'s, else computed
        from ``results`` against ``reference`` (groups of the same name).
        """
        if status not in L.STATUSES:
            raise ValueError(f"status must be one of {L.STATUSES}, got {status!r}")
        if self._closed:
            return
        self._stop.set()
        if self._timer is not None:
            self._timer.join()
        with self._lock:
            try:
                self._raise_background_error()
                self._write_pending(final=True)
                e = self._entry
                stats = statistics if statistics is not None else self._statistics
                if stats is None:
                    stats = self._compute_statistics()
                write_text(e, "statistics", L.dumps(stats or {}), content_type="application/json")
                self._f.flush()
                # the end marker, last of all
                end = e.create_group(L.END_GROUP, track_order=True)
                end.attrs["NX_class"] = "NXcollection"
                stop = utc_now()
                write_text(end, "status", status)
                write_text(end, "stop_time", stop)
                if note:
                    write_text(end, "message", note)
                write_text(end, "n_samples", L.dumps(self.n_samples()),
                           content_type="application/json")
                write_text(e, "end_time", stop)
                self._f.flush()
            finally:
                self._closed = True
                self._f.close()

    def _compute_statistics(self) -> dict:
        from core.session.statistics import compute_statistics

        e = self._entry
        if "results" not in e or "reference" not in e:
            return {}

        def load(section):
            out, units = {}, {}
            for gname, g in e[section].items():
                out[gname] = {}
                for n, ds in g.items():
                    out[gname][n] = ds.asstr()[()] if ds.dtype.kind == "O" else ds[()]
                    units[f"{section}/{gname}/{n}"] = ds.attrs.get("units", "")
            return out, units

        res, ures = load("results")
        ref, uref = load("reference")
        return compute_statistics(res, ref, {**ures, **uref})
