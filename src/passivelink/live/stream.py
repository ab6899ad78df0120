"""Rows to disk as they are produced: an Arrow IPC stream of record batches, one per chunk.

A node (and the proxy) must not keep an hours-long run in memory, and must not lose it to a crash.
`RowStream` appends chunks of rows (float64, fixed columns) to `<name>.arrows`, an Arrow IPC
*stream*: a schema message (carrying the run's metadata) followed by one record batch per chunk,
each flushed to the OS when written. The stream format needs no footer, so after a kill -9 the file
reads back up to the last complete batch (`read_stream`); a batch cut short by the kill is ignored.
Writing happens on a background thread (Arrow releases the GIL while it encodes and writes), so
the real-time loop only copies the chunk and hands it over.

`RowStore`s are what a node logs into: `MemoryRows` (all rows in one array: in-process use, tests)
and `StreamRows` (two chunks in memory, the older one handed to a RowStream when the newer one is
entered; memory stays flat whatever the duration). When the run ends, `stream_to_parquet` turns
the stream into the usual Parquet trace batch by batch (memory: one batch).
"""

from __future__ import annotations

import json
import os
import queue
import threading
from pathlib import Path

import numpy as np

STREAM_SUFFIX = ".arrows"
# Rows per Parquet row group when a stream becomes a Parquet file: the stream's 1 s batches are
# joined (a row group per batch would put ~3,600 row groups' metadata per hour in the footer,
# which every reader holds), and a reader in batches (live/merge.py) holds one group's pages at most.
ROW_GROUP_ROWS = 65536
_META_KEY = b"passivelink"  # the key trace/trace.py embeds its metadata under


class RowStream:
    """Appends float64 row chunks to an Arrow IPC stream file on a writer thread."""

    def __init__(self, path: str | Path, columns: tuple[str, ...], meta: dict, key: bytes = _META_KEY):
        import pyarrow as pa  # lazy: ~0.2 s, paid when the node opens its output, before step 0

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = tuple(columns)
        self.schema = pa.schema([(c, pa.float64()) for c in self.columns],
                                metadata={key: json.dumps(meta).encode()})
        self._file = open(self.path, "wb")
        self._writer = pa.ipc.new_stream(self._file, self.schema)
        self._file.flush()
        self._queue: queue.Queue = queue.Queue()
        self.rows_written = 0
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"stream-{self.path.name}", daemon=True)
        self._thread.start()

    def _run(self):
        import pyarrow as pa

        while True:
            chunk = self._queue.get()
            if chunk is None:
                break
            try:
                batch = pa.RecordBatch.from_arrays([pa.array(chunk[:, i]) for i in range(chunk.shape[1])],
                                                   schema=self.schema)
                self._writer.write_batch(batch)
                self._file.flush()  # in the OS from here: survives a kill -9 of this process
                self.rows_written += chunk.shape[0]
            except BaseException as exc:  # a full disk must not stop the loop; reported at close
                self.error = exc

    def append(self, rows: np.ndarray) -> None:
        """Queue a copy of `rows` (n x len(columns)) for writing."""
        if rows.shape[0]:
            self._queue.put(np.array(rows, dtype=np.float64, copy=True))

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        try:
            self._writer.close()
        finally:
            self._file.close()
        if self.error is not None:
            raise OSError(f"{self.path}: writing the row stream failed ({self.error})")


def read_stream(path: str | Path, key: bytes = _META_KEY) -> tuple[np.ndarray, dict, bool]:
    """(rows, metadata, complete) of a row stream; `complete` is False if it ends in a cut batch
    (the writer was killed): the rows are those of every whole batch."""
    import pyarrow as pa

    with open(path, "rb") as fh:
        try:
            reader = pa.ipc.open_stream(fh)
        except (pa.ArrowInvalid, OSError, EOFError):  # cut inside the schema message: nothing to read
            return np.zeros((0, 0)), {"columns": []}, False
        meta = json.loads((reader.schema.metadata or {}).get(key, b"{}"))
        ncol = len(reader.schema.names)
        parts, complete = [], True
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError, EOFError):
                complete = False
                break
            parts.append(np.column_stack([batch.column(i).to_numpy(zero_copy_only=False) for i in range(ncol)])
                         if batch.num_rows else np.zeros((0, ncol)))
    rows = np.concatenate(parts) if parts else np.zeros((0, ncol))
    meta["columns"] = list(reader.schema.names)
    return rows, meta, complete


def stream_summary(path: str | Path, key: bytes = _META_KEY) -> tuple[dict, int, bool]:
    """(metadata, rows, complete) of a row stream, read batch by batch (nothing kept): `complete`
    is False if it ends in a batch cut by a kill."""
    import pyarrow as pa

    with open(path, "rb") as fh:
        reader = pa.ipc.open_stream(fh)
        meta = json.loads((reader.schema.metadata or {}).get(key, b"{}"))
        rows, complete = 0, True
        while True:
            try:
                rows += reader.read_next_batch().num_rows
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError, EOFError):
                complete = False
                break
    return meta, rows, complete


def _stream_batches(fh):
    """The whole record batches of an open row stream (a batch cut by a kill ends it)."""
    import pyarrow as pa

    reader = pa.ipc.open_stream(fh)
    yield reader.schema
    while True:
        try:
            yield reader.read_next_batch()
        except StopIteration:
            return
        except (pa.ArrowInvalid, OSError, EOFError):
            return


def stream_to_parquet(stream_path: str | Path, parquet_path: str | Path, meta: dict, key: bytes = _META_KEY,
                      digest_key: bytes | None = b"passivelink.sha256") -> Path:
    """Write the stream's rows as a Parquet file (metadata `meta`, the trace's), batch by batch,
    to a temporary name and rename it into place. Page checksums cover the numbers; `digest_key`
    (None: none) gets the sha256 of the metadata, column names and types and row count, as
    Trace.to_parquet writes it (core/io.footer_digest), so a reader can verify the footer too."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..core.io import atomic_write
    from ..core.io import footer_digest

    meta_bytes = json.dumps(meta).encode()
    with open(stream_path, "rb") as fh:  # first pass: the row count, which the digest covers
        it = _stream_batches(fh)
        schema = next(it)
        rows = sum(b.num_rows for b in it)
    md = {key: meta_bytes}
    if digest_key is not None:
        md[digest_key] = footer_digest(meta_bytes, schema, rows).encode()
    schema = schema.with_metadata(md)

    def write(tmp):
        with open(stream_path, "rb") as fh:
            it = _stream_batches(fh)
            next(it)
            with pq.ParquetWriter(tmp, schema, write_page_checksum=True) as w:
                wrote, group = 0, []
                for batch in it:
                    if wrote + batch.num_rows > rows:  # the stream grew meanwhile: the digest's rows only
                        batch = batch.slice(0, rows - wrote)
                    group.append(batch)
                    wrote += batch.num_rows
                    if sum(b.num_rows for b in group) >= ROW_GROUP_ROWS:
                        w.write_table(pa.Table.from_batches(group, schema=schema))
                        group = []
                    if wrote >= rows:
                        break
                if group or not wrote:
                    w.write_table(pa.Table.from_batches(group, schema=schema) if group else schema.empty_table())

    return atomic_write(Path(parquet_path), write)


class MemoryRows:
    """Every row in one preallocated array (NaN-filled)."""

    def __init__(self, n_steps: int, width: int):
        self.array = np.full((n_steps, width), np.nan)

    def row(self, n: int) -> np.ndarray:
        return self.array[n]

    def finish(self, valid: int) -> None:
        pass

    def rows(self, valid: int) -> np.ndarray:
        return self.array[:valid]


class StreamRows:
    """Two chunks of `chunk` rows in memory; entering chunk c + 1 hands chunk c to `stream` (row
    n - 1 stays readable for row n, as the coasting step needs). Rows must be entered in order."""

    def __init__(self, stream: RowStream, width: int, chunk: int):
        self.stream = stream
        self.chunk = max(1, int(chunk))
        self.buf = np.full((2 * self.chunk, width), np.nan)
        self.current = 0  # chunk index being filled
        self.flushed = 0  # rows handed to the stream

    def row(self, n: int) -> np.ndarray:
        c = n // self.chunk
        while c > self.current:  # entering a new chunk: the previous one is complete
            self._flush_chunk(self.current)
            self.current += 1
            half = (self.current % 2) * self.chunk
            self.buf[half:half + self.chunk] = np.nan
        return self.buf[n % (2 * self.chunk)]

    def _flush_chunk(self, c: int) -> None:
        half = (c % 2) * self.chunk
        self.stream.append(self.buf[half:half + self.chunk])
        self.flushed = (c + 1) * self.chunk

    def finish(self, valid: int) -> None:
        """Hand the rows of the last, partly filled chunk to the stream, and close it."""
        start = self.current * self.chunk
        if valid > start:
            half = (self.current % 2) * self.chunk
            self.stream.append(self.buf[half:half + valid - start])
            self.flushed = valid
        self.stream.close()

    def rows(self, valid: int) -> np.ndarray:
        return read_stream(self.stream.path)[0][:valid]


def remove_quietly(path: str | Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
