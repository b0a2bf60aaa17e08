"""Flight recordings in the format of docs/spec/recording.md: write (streaming), read, validate.

A recording is CSV (optionally .csv.gz): `# key: value` metadata lines, one
header row, one row per sample; a blank field is a missing value (NaN), e.g.
Optitrack rows where the tracker lost the body.  `RecordingWriter` appends rows
and flushes as it goes, so a killed process leaves a readable file.
"""
from __future__ import annotations

import gzip
import io
import math
import re
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np

REQUIRED = ["t", "pwm1", "pwm2", "pwm3", "pwm4"]
GZIP_MAGIC = b"\x1f\x8b"


class RecordingError(ValueError):
    """A file that is not a usable recording; the message says why."""


@dataclass
class Recording:
    """Columns by name (float arrays of equal length) and the metadata of the header comments."""

    columns: dict[str, np.ndarray]
    meta: dict[str, str] = field(default_factory=dict)
    flight_starts: list[int] = field(default_factory=lambda: [0])    # row where each flight begins

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(self.columns["t"]) if "t" in self.columns else 0

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    @classmethod
    def from_array(cls, names: list[str], rows: np.ndarray, meta: dict | None = None) -> "Recording":
        rows = np.asarray(rows, float).reshape(-1, len(names))
        return cls({n: rows[:, i].copy() for i, n in enumerate(names)}, dict(meta or {}))

    def without_truth(self) -> "Recording":
        """The same recording without the simulator's `true_` columns (what a real flight has)."""
        return Recording({k: v for k, v in self.columns.items() if not k.startswith("true_")}, dict(self.meta))

    def slice(self, mask: np.ndarray) -> "Recording":
        return Recording({k: v[mask] for k, v in self.columns.items()}, dict(self.meta))

    def flights(self) -> list["Recording"]:
        """One recording per flight (time restarts between flights in a multi-flight file)."""
        edges = list(self.flight_starts) + [len(self)]
        if len(edges) <= 2:
            return [self]
        return [Recording({k: v[a:b] for k, v in self.columns.items()}, {**self.meta, "flight": f"{i + 1}"})
                for i, (a, b) in enumerate(zip(edges[:-1], edges[1:]))]


GZIP_WRITE_LEVEL = 6     # zlib's default: a third of the CSV's size at a fraction of level 9's CPU


def _format_rows(rows: np.ndarray) -> str:
    """CSV lines of a (n, m) block: shortest round-trip decimals, NaN as a blank field.

    pyarrow's C++ writer, about four times faster than repr per value and outside the GIL
    (a recording's rows are formatted beside the 200 Hz loop)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    rows = np.ascontiguousarray(rows, dtype=float)
    if rows.size == 0:
        return ""
    nan = np.isnan(rows)
    table = pa.Table.from_arrays([pa.array(rows[:, i], mask=nan[:, i]) for i in range(rows.shape[1])],
                                 names=[str(i) for i in range(rows.shape[1])])
    buf = io.BytesIO()
    pacsv.write_csv(table, buf, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    return buf.getvalue().decode("ascii")


def _open_text(path: Path, mode: str):
    if path.suffix == ".gz":
        binary = mode.replace("t", "") + "b"
        kw = {"compresslevel": GZIP_WRITE_LEVEL} if "r" not in mode else {}
        return io.TextIOWrapper(gzip.open(path, binary, **kw), newline="")
    return open(path, mode, newline="")


class RecordingWriter:
    """Streaming writer: header first, then rows; flushed every `flush_every` rows (and on close)."""

    def __init__(self, path: str | Path, names: list[str], meta: dict | None = None, flush_every: int = 200):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.names = list(names)
        self._f = _open_text(self.path, "wt")
        for k, v in (meta or {}).items():
            self._f.write(f"# {k}: {v}\n")
        self._f.write(",".join(self.names) + "\n")
        self._f.flush()
        self.flush_every = flush_every
        self._pending = 0
        self.rows_written = 0

    def write_rows(self, rows: np.ndarray) -> None:
        rows = np.atleast_2d(rows)
        if rows.shape[1] != len(self.names):
            raise ValueError(f"row has {rows.shape[1]} values, header has {len(self.names)} columns")
        self._f.write(_format_rows(rows))
        self.rows_written += len(rows)
        self._pending += len(rows)
        if self._pending >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        self._f.flush()
        self._pending = 0

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def write_recording(path: str | Path, rec: Recording) -> Path:
    names = rec.names
    with RecordingWriter(path, names, rec.meta, flush_every=10**9) as w:
        if len(rec):
            w.write_rows(np.column_stack([rec.columns[n] for n in names]))
    return Path(path)


MAX_ROWS = 1_440_000            # two hours at 200 Hz
MAX_COLUMNS = 512
MAX_LINE_BYTES = 65_536
MAX_TEXT_BYTES = 2_000_000_000   # CSV text read (after decompression)
GZIP_MAX_RATIO = 100             # text per compressed byte; recordings compress 3-30 times
GZIP_RATIO_FLOOR = 16_000_000    # below this much text the ratio is not judged
CHUNK_LINES = 200                  # one C call (regex, loadtxt) per chunk holds the GIL: keep it short
_BLANK = re.compile(r"(?m)(?:^|(?<=,))(?=,|\n)")     # an empty field (every line ends in a newline)


class _GzipLines:
    """Lines of a gzip stream, decoded incrementally in bounded pieces.

    Unlike `gzip.GzipFile` behind a buffer, a stream cut short (a server killed mid-write, no trailer) yields
    everything up to the writer's last sync flush instead of an EOFError that loses the buffered part; several
    concatenated gzip members read as one text.  `n` counts the compressed bytes read (the bomb ratio check).
    """

    PIECE = 1 << 20            # at most this much decompressed text per step

    def __init__(self, raw):
        self.raw, self.n, self.buf, self.eof = raw, 0, b"", False
        self.d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        self.pending = b""

    def _fill(self) -> None:
        if not self.pending:
            chunk = self.raw.read(1 << 16)
            if not chunk:
                self.eof = True
                return
            self.n += len(chunk)
            self.pending = chunk
        data = self.d.decompress(self.pending, self.PIECE)
        self.pending = self.d.unconsumed_tail
        if self.d.eof:
            rest = self.d.unused_data + self.pending
            self.d = zlib.decompressobj(16 + zlib.MAX_WBITS)
            self.pending = rest
        self.buf += data

    def readline(self, limit: int) -> bytes:
        while b"\n" not in self.buf and len(self.buf) < limit and not self.eof:
            self._fill()
        i = self.buf.find(b"\n", 0, limit)
        n = i + 1 if i >= 0 else min(len(self.buf), limit)
        line, self.buf = self.buf[:n], self.buf[n:]
        return line

    def close(self) -> None:
        pass


class _Reader:
    """Lines of a .csv / .csv.gz with the byte, line-length and decompression budgets enforced as it reads."""

    def __init__(self, path: Path, max_bytes: int):
        self.path, self.max_bytes, self.text_bytes = path, max_bytes, 0
        self.raw = open(path, "rb")
        self.counter = None
        if self.raw.read(2) == GZIP_MAGIC:      # by content, not by name: a .csv that is gzip reads too
            self.raw.seek(0)
            self.counter = self.stream = _GzipLines(self.raw)
        else:
            self.raw.seek(0)
            self.stream = self.raw

    def close(self):
        self.stream.close()
        self.raw.close()

    def readline(self, lineno: int) -> str | None:
        line = self.stream.readline(MAX_LINE_BYTES + 1)
        if not line:
            return None
        if len(line) > MAX_LINE_BYTES and not line.endswith(b"\n"):
            raise RecordingError(f"{self.path}: line {lineno}: longer than {MAX_LINE_BYTES} bytes")
        self.text_bytes += len(line)
        if self.text_bytes > self.max_bytes:
            raise RecordingError(f"{self.path}: more than {self.max_bytes} bytes of CSV text")
        if self.counter is not None and self.text_bytes > GZIP_RATIO_FLOOR \
                and self.text_bytes > GZIP_MAX_RATIO * max(self.counter.n, 1):
            raise RecordingError(f"{self.path}: decompresses to more than {GZIP_MAX_RATIO} times its size; "
                                 "not a recording (a compression bomb?)")
        try:
            return line.decode("utf-8")
        except UnicodeDecodeError:
            raise RecordingError(f"{self.path}: line {lineno}: not UTF-8 text") from None


def _parse_chunk(lines: list[str], linenos: list[int], ncol: int, source: str) -> np.ndarray:
    """Rows of one chunk of data lines (blank fields are NaN); the first bad line is named."""
    text = "".join(lines).replace("\r", "")
    if ",," in text or ",\n" in text or "\n," in text or text.startswith(","):   # an empty field somewhere
        text = _BLANK.sub("nan", text)       # (the substring tests are C speed; the regex is 0.8 s per 22 MB)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = np.loadtxt(io.StringIO(text), delimiter=",", dtype=float, ndmin=2, comments=None)
        if a.shape[1] == ncol and a.shape[0] == len(lines):
            return a
    except ValueError:
        pass
    for line, no in zip(lines, linenos):         # the slow path, only to say which line is wrong
        parts = line.rstrip("\r\n").split(",")
        if len(parts) != ncol:
            raise RecordingError(f"{source}: line {no}: expected {ncol} fields, found {len(parts)}")
        try:
            [float(p) if p.strip() else math.nan for p in parts]
        except ValueError:
            raise RecordingError(f"{source}: line {no}: not a number in '{line.strip()[:60]}'") from None
    raise RecordingError(f"{source}: line {linenos[0]}: cannot read this block of rows")


def _read_csv(path: Path, max_rows: int, max_bytes: int) -> Recording:
    try:
        size = path.stat().st_size
    except OSError as e:
        raise RecordingError(f"{path}: cannot read: {e.strerror or e}") from None
    if size > max_bytes:
        raise RecordingError(f"{path}: {size} bytes; at most {max_bytes}")
    try:
        r = _Reader(path, max_bytes)
    except OSError as e:
        raise RecordingError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        return _read_lines(r, path, max_rows)
    except (OSError, EOFError, zlib.error) as e:
        raise RecordingError(f"{path}: cannot read: {getattr(e, 'strerror', None) or e}") from None
    finally:
        r.close()


def _read_lines(r: _Reader, path: Path, max_rows: int) -> Recording:
    meta: dict[str, str] = {}
    lineno = 0
    while True:
        lineno += 1
        line = r.readline(lineno)
        if line is None:
            raise RecordingError(f"{path}: no header row")
        if not line.startswith("#"):
            if line.strip():
                break
            continue
        body = line[1:].strip()
        if ":" in body and len(meta) < 1000:
            k, v = body.split(":", 1)
            meta[k.strip()] = v.strip()
    names = [n.strip() for n in line.strip().split(",")]
    if len(names) > MAX_COLUMNS:
        raise RecordingError(f"{path}: line {lineno}: {len(names)} columns; at most {MAX_COLUMNS}")
    if len(set(names)) != len(names):
        raise RecordingError(f"{path}: duplicate column names in the header")
    ncol, chunks, nrows = len(names), [], 0
    lines, linenos, last = [], [], None
    while True:
        lineno += 1
        line = r.readline(lineno)
        if line is not None and not line.strip():
            continue
        if line is not None and last is not None:
            lines.append(last[0])
            linenos.append(last[1])
        if line is None or len(lines) >= CHUNK_LINES:
            if lines:
                nrows += len(lines)
                if nrows > max_rows:
                    raise RecordingError(f"{path}: more than {max_rows} rows; split the recording")
                chunks.append(_parse_chunk(lines, linenos, ncol, str(path)))
                lines, linenos = [], []
        if line is None:
            break
        last = (line if line.endswith("\n") else line + "\n", lineno)
    if last is not None:
        # the last line may be torn (process killed mid-write): dropped when it has too few fields
        tail = last[0].rstrip("\r\n").split(",")
        if len(tail) == ncol:
            chunks.append(_parse_chunk([last[0]], [last[1]], ncol, str(path)))
        elif len(tail) > ncol:
            raise RecordingError(f"{path}: line {last[1]}: expected {ncol} fields, found {len(tail)}")
    rows = np.concatenate(chunks) if chunks else np.zeros((0, ncol))
    del chunks
    return Recording({n: np.ascontiguousarray(rows[:, i]) for i, n in enumerate(names)}, meta)


def read_csv(path: str | Path, require: list[str] | None = None, max_rows: int = MAX_ROWS,
             max_bytes: int = MAX_TEXT_BYTES) -> Recording:
    """Read our own recording CSV (plain or gzip, told apart by content), streaming.

    The parser of the `ours` format; every caller reads through the one door,
    `sim.readers.read_recording`, which picks the format.  Memory is the rows (at most max_rows) and
    one chunk of text; max_bytes bounds the text read (and the file), and a gzip stream that inflates
    more than GZIP_MAX_RATIO times is refused.  A file of several flights (time restarting, as
    `qball emulate --record` writes one per flight) is read whole: `rec.flight_starts` gives where
    each begins, `rec.flights()` splits it; within a flight time must strictly increase.
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    rec = _read_csv(path, max_rows, max_bytes)
    missing = [c for c in (require if require is not None else REQUIRED) if c not in rec]
    if missing:
        raise RecordingError(f"{path}: missing required column(s): {', '.join(missing)}")
    if len(rec):
        t = rec["t"]
        if not np.all(np.isfinite(t)):
            raise RecordingError(f"{path}: column 't' has a blank or non-finite value at row "
                                 f"{int(np.argmax(~np.isfinite(t))) + 1}")
        d = np.diff(t)
        if np.any(d == 0):
            i = int(np.argmax(d == 0)) + 1
            raise RecordingError(f"{path}: column 't' must be strictly increasing: data row {i + 1} repeats "
                                 f"t = {t[i]:g}")
        rec.flight_starts = [0] + [int(i) + 1 for i in np.flatnonzero(d < 0)]
    return rec


def simulated_meta(mission: str, sim, gains, /, **extra) -> dict:
    """The header of a simulated flight's recording (sim: a SimConfig, gains: a GainsConfig): vehicle, source,
    rate, mission, controller, then `extra` in its order, then the integrator and kinematics."""
    return {"vehicle": sim.vehicle.name, "source": "sim", "rate_hz": f"{1.0 / sim.settings.dt_s:g}",
            "mission": mission, "controller": gains.controller, **extra,
            "integrator": sim.settings.integrator, "kinematics": sim.settings.kinematics}
