"""A Parquet file of float columns read in row batches, its page checksums verified as it is read
(node traces, merged traces and proxy logs: live/merge.py, live/proxy.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..trace.trace import TraceError, _short

BATCH_ROWS = 65536


class ParquetRows:
    """A Parquet file of float columns read in row batches, page checksums verified."""

    def __init__(self, path: str | Path, where: str):
        import pyarrow.parquet as pq

        self.path, self.where = Path(path), where
        if not self.path.is_file():
            raise TraceError(f"{where}: cannot read as Parquet (not a file)")
        try:
            # pages read through a buffer, not whole column chunks (pre_buffer): a file written as one
            # row group (Trace.to_parquet) would otherwise be read into memory whole
            self.file = pq.ParquetFile(self.path, page_checksum_verification=True, pre_buffer=False,
                                       buffer_size=1 << 20)
            self.schema = self.file.schema_arrow
        except Exception as exc:  # OSError, ArrowInvalid & co. for a corrupt or non-Parquet file
            raise TraceError(f"{where}: cannot read as Parquet ({type(exc).__name__}: {_short(exc)})") from None
        self.num_rows = self.file.metadata.num_rows
        self.columns = tuple(self.schema.names)

    def batches(self, columns, batch_rows: int = BATCH_ROWS):
        """Arrays (rows x len(columns), float64; NaN for a column the file lacks), in order."""
        have = [c for c in columns if c in self.columns]
        try:
            for b in self.file.iter_batches(batch_size=batch_rows, columns=have, use_threads=False):
                out = np.full((b.num_rows, len(columns)), np.nan)
                for i, c in enumerate(columns):
                    if c in self.columns:
                        out[:, i] = b.column(have.index(c)).to_numpy(zero_copy_only=False).astype(np.float64)
                yield out
        except TraceError:
            raise
        except Exception as exc:  # a page checksum fails, a page is cut
            raise TraceError(f"{self.where}: cannot read as Parquet ({type(exc).__name__}: {_short(exc)})") from None
