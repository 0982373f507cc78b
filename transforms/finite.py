"""The finite-value rule of the data contract: no NaN or infinity where a frame table marks a value valid.

Ingest applies it to every frame table before anything of the episode is written; export applies it
again to what it reads (a frame table edited after ingest), and `export --check` to the exported rows.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
from numpy.typing import NDArray

from schemas.arrow import list_rows

# frame-table value column -> the column that says where it is valid (schemas.FRAME)
VALIDITY_COLUMNS = {
    "state": "state_mask",
    "action": "action_mask",
    "camera_pose": "camera_pose_valid",
    "base_velocity": "base_velocity_valid",
}


@dataclass(frozen=True)
class NonFinite:
    """The first value that breaks the rule: `column[row, dim]` is `value`, and `validity` marks it valid."""

    column: str
    validity: str
    row: int
    dim: int
    value: float

    def describe(self) -> str:
        return (
            f"{self.column}[{self.row}, {self.dim}] is {self.value} but {self.validity} marks it valid "
            f"(frame {self.row}); a value that is not finite is never stored as valid"
        )


def first_nonfinite(values: NDArray[Any], valid: NDArray[Any]) -> tuple[int, int] | None:
    """(row, dim) of the first value of `values[N, D]` that `valid` ([N, D], or [N] for whole rows)
    marks valid and that is NaN or infinite; None when there is none."""
    values = np.asarray(values).reshape(len(values), -1)
    valid = np.asarray(valid, dtype=bool).reshape(len(values), -1)
    if valid.shape[1] != values.shape[1]:
        valid = np.repeat(valid[:, :1], values.shape[1], axis=1)
    bad = valid & ~np.isfinite(values)
    if not bad.any():
        return None
    row, dim = np.argwhere(bad)[0]
    return int(row), int(dim)


def first_nonfinite_valid(table: pa.Table, columns: dict[str, str] = VALIDITY_COLUMNS) -> NonFinite | None:
    """The first value of `table` that breaks the rule, for each value column -> validity column of
    `columns` present in the table (fixed-size list values, a list or one flag per row of validity)."""
    for column, validity in columns.items():
        if column not in table.column_names or validity not in table.column_names:
            continue
        flat = list_rows(table.column(column), width=1)
        mask = list_rows(table.column(validity), width=1)
        found = first_nonfinite(flat, mask)
        if found is not None:
            row, dim = found
            return NonFinite(column, validity, row, dim, float(flat[row, dim]))
    return None
