"""What a CSV sensor file looks like before pandas parses it: separator, decimal mark,
rows with a wrong number of fields, a last line cut off.

pandas reads a short row as missing values at its end (a value dropped in the middle of a
row would shift the rest into the wrong columns, silently), reads a last line cut off by
an interrupted writer as a valid, shorter number, and reads a semicolon-separated file as
one column. :func:`scan_csv` finds these from the bytes, a block at a time (memory is one
block whatever the file's size), so that :func:`chaintension.io.sensor_table.read_sensor_table`
can refuse or say what it did. Written by hand: neither pandas nor the ``csv`` module
reports field counts per line without parsing every field in Python.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DataError

__all__ = ["CsvLayout", "scan_csv"]

_BLOCK = 1 << 24  # bytes per block of the scan


@dataclass(frozen=True)
class CsvLayout:
    """How a CSV file is written.

    Attributes
    ----------
    sep : str
        Field separator (``,``, ``;`` or a tab).
    decimal : str
        Decimal mark (``.``, or ``,`` where the separator is ``;`` or a tab).
    unterminated : bool
        The last line has no line end: a write was cut off (the line is to be dropped).
    data_rows : int
        Lines after the header that hold data (the unterminated one included).
    """

    sep: str
    decimal: str
    unterminated: bool
    data_rows: int


def _sniff(header: str, sample: str) -> tuple[str, str]:
    counts = {s: header.count(s) for s in (",", ";", "\t")}
    sep = max(counts, key=counts.get)
    if counts[sep] == 0:
        return ",", "."
    decimal = "."
    if sep != ",":
        # decimal commas: digits on both sides of a comma in the data lines
        import re

        if re.search(r"\d,\d", sample) and not re.search(r"\d\.\d", sample):
            decimal = ","
    return sep, decimal


def scan_csv(path: str | Path, *, source: str | None = None) -> CsvLayout:
    """Check the shape of every line of a CSV file.

    Parameters
    ----------
    path : path-like
    source : str, optional
        How messages name the file.

    Returns
    -------
    CsvLayout

    Raises
    ------
    DataError
        An empty file, or a data line (not the last, unterminated one) with another number
        of fields than the header, naming the first such line (1 = the header).
    """
    p = Path(path)
    source = source or repr(str(p))
    with open(p, "rb") as fh:
        head = fh.read(1 << 16)
    if not head.strip():
        raise DataError(f"cannot read sensor file {source}: the file is empty")
    text = head.decode("utf-8", errors="replace")
    header, _, rest = text.partition("\n")
    sep, decimal = _sniff(header, rest[:4096])
    want = header.count(sep)
    code_sep, code_nl = ord(sep), ord("\n")
    bad_row = None
    line = 0  # lines whose end has been seen
    carry = 0  # separators on the current (unfinished) line
    last_byte = b""
    with open(p, "rb") as fh:
        while True:
            buf = fh.read(_BLOCK)
            if not buf:
                break
            last_byte = buf[-1:]
            a = np.frombuffer(buf, dtype=np.uint8)
            nl = np.flatnonzero(a == code_nl)
            seps = np.cumsum(a == code_sep, dtype=np.int64)
            if nl.size:
                at_nl = seps[nl]
                per_line = np.diff(np.concatenate([[0], at_nl]))
                per_line[0] += carry
                # blank lines (two line ends in a row, or \r\n only) are skipped by pandas
                starts = np.concatenate([[-1], nl[:-1]])
                blank = (nl - starts) <= 1
                blank |= (nl - starts == 2) & (a[np.maximum(nl - 1, 0)] == ord("\r"))
                wrong = np.flatnonzero((per_line != want) & ~blank)
                if line == 0:
                    wrong = wrong[wrong > 0]  # the header itself
                if wrong.size and bad_row is None:
                    k = int(wrong[0])
                    bad_row = (line + k, int(per_line[k]))
                carry = int(seps[-1] - at_nl[-1])
                line += nl.size
            else:
                carry += int(seps[-1])
    unterminated = last_byte not in (b"\n", b"")
    data_rows = line - 1 + (1 if unterminated else 0)
    if bad_row is not None:
        row, n_sep = bad_row
        raise DataError(f"{source}: line {row + 1} has {n_sep + 1} fields, the header "
                        f"{want + 1}: a value is missing or extra, so the values after it "
                        "would be read into the wrong columns; fix or remove the row")
    return CsvLayout(sep=sep, decimal=decimal, unterminated=unterminated,
                     data_rows=max(data_rows, 0))
