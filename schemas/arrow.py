"""numpy ↔ Arrow for the fixed-size-list columns every table holds ([N, D] vectors, one list per row).

One pair of helpers for every stage: `fixed_list` writes an [N, D] array as a `FixedSizeListArray`,
`list_rows` reads a list column back as [N, D] (slices respected, scalars as D = 1 only when asked).
"""

from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import DTypeLike, NDArray


def fixed_list(values: NDArray[Any], dtype: DTypeLike = np.float32) -> pa.FixedSizeListArray:
    """An [N, D] array as an Arrow fixed-size list of D values per row, in `dtype`."""
    values = np.ascontiguousarray(values, dtype=dtype)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def list_rows(column: pa.Array | pa.ChunkedArray, width: int | None = None) -> NDArray[Any]:
    """A list column as [N, D]: fixed-size lists give D = their size, variable lists D = `width`
    (or the flat values split evenly over the rows); a scalar column gives [N] (or [N, 1] with width=1)."""
    col = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(col)
    if pa.types.is_fixed_size_list(col.type):
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False)).reshape(n, col.type.list_size)
    if pa.types.is_list(col.type) or pa.types.is_large_list(col.type):
        flat = np.asarray(col.flatten().to_numpy(zero_copy_only=False))
        if width is not None:
            return flat.reshape(n, width)
        return flat.reshape(n, -1) if n else flat.reshape(0, 0)
    flat = np.asarray(col.to_numpy(zero_copy_only=False))
    return flat.reshape(n, 1) if width == 1 else flat
