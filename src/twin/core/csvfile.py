"""Reading the CSV files a user gives (spin profiles, design lists, accelerometer records): one
reader, so that every such file is opened, decoded and refused the same way."""

from __future__ import annotations

import csv
import math
from pathlib import Path


def read_rows(path: str | Path, where: str, *, skip_blank: bool = False) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """(the header's cells, stripped; each data row as (its line number, its cells)) of a UTF-8 CSV
    file (a byte-order mark, as Excel's "CSV UTF-8" writes, is dropped). Blank rows at the end are
    dropped; skip_blank: blank rows anywhere (else the caller sees them, as empty cells).
    InputError naming `where` (e.g. "record 'a.csv'") for a file that cannot be read, is not
    UTF-8 text, is not CSV or is empty."""
    from twin.core.errors import InputError

    try:
        with Path(path).open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except OSError as e:
        raise InputError(f"cannot read {where}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise InputError(f"{where} is not UTF-8 text") from None
    except csv.Error as e:
        raise InputError(f"{where} is not valid CSV: {e}") from None
    numbered = [(n, row) for n, row in enumerate(rows, start=1)
                if not skip_blank or any(cell.strip() for cell in row)]
    while numbered and not any(cell.strip() for cell in numbered[-1][1]):
        numbered.pop()
    if not numbered:
        raise InputError(f"{where} is empty")
    (_, header), *data = numbered
    return [h.strip() for h in header], data


def number_cell(text: str, line: int, column: str, where: str) -> float:
    """One cell of a numeric column as a finite float; InputError naming the file, line and column
    for an empty cell, one that is not a number, NaN or an infinity."""
    from twin.core.errors import InputError

    s = text.strip()
    if not s:
        raise InputError(f"{where} line {line}: column {column} is empty")
    try:
        v = float(s)
    except ValueError:
        raise InputError(f"{where} line {line}: column {column} is not a number: {s!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{where} line {line}: column {column} is {s!r} (NaN or infinite values are not allowed)")
    return v


def number_table(header: list[str], rows: list[tuple[int, list[str]]], names: list[str], where: str,
                 shown: dict[str, str] | None = None):
    """The named columns of read_rows' rows as a float array (rows x names); InputError for an empty
    row, a row whose cell count is not the header's, or a cell number_cell refuses. shown: the name
    to give a column in messages (the header's own spelling), where it is not the name itself."""
    import numpy as np

    from twin.core.errors import InputError

    cols = [header.index(c) for c in names]
    data = np.empty((len(rows), len(names)))
    for i, (line, row) in enumerate(rows):
        if not any(c.strip() for c in row):
            raise InputError(f"{where} line {line} is empty")
        if len(row) != len(header):
            raise InputError(f"{where} line {line} has {len(row)} cells; the header has {len(header)}")
        for j, (c, name) in enumerate(zip(cols, names)):
            data[i, j] = number_cell(row[c], line, (shown or {}).get(name, name), where)
    return data
