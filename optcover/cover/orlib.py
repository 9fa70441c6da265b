"""Reader of Beasley's OR-Library set-covering files (``scp41.txt`` ... ``scpd5.txt``).

Format (whitespace separated; line breaks carry no meaning)::

    m n                      rows (elements to cover), columns (sets)
    c(1) ... c(n)            column costs
    for each row i = 1..m:   k(i), then k(i) column indices (1-based) that cover row i
"""

from __future__ import annotations

import os

import numpy as np
import scipy.sparse as sp

from ..errors import OptcoverError


def read_orlib(path) -> tuple[sp.csr_array, np.ndarray]:
    """Read an OR-Library set-covering instance.

    Parameters
    ----------
    path : str or os.PathLike
        The instance file.

    Returns
    -------
    matrix : (n, m) csr_array of bool
        ``matrix[j, i]`` true iff column (set) ``j`` covers row (element) ``i``: the orientation
        :func:`optcover.cover.solve` takes (sets x elements).
    costs : (n,) float64
        Column costs.

    Raises
    ------
    OptcoverError
        The file cannot be read or does not follow the format; the message names the file.
    """
    name = os.fspath(path)
    try:
        with open(name, encoding="ascii", errors="strict") as handle:
            text = handle.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise OptcoverError(f"cannot read OR-Library file {name}: {exc}") from None
    tokens = text.split()
    try:
        values = np.array(tokens, dtype=np.float64)
    except ValueError:
        bad = next(t for t in tokens if not _is_number(t))
        raise OptcoverError(f"{name}: not a number: {bad!r}") from None
    if values.size < 2:
        raise OptcoverError(f"{name}: empty or truncated header (expected 'm n')")
    m, n = values[0], values[1]
    if m != int(m) or n != int(n) or m < 1 or n < 1:
        raise OptcoverError(f"{name}: header must be two positive integers 'm n', got {m:g} {n:g}")
    m, n = int(m), int(n)
    if values.size < 2 + n:
        raise OptcoverError(f"{name}: file ends inside the {n} column costs")
    costs = values[2 : 2 + n].copy()
    if not np.all(np.isfinite(costs)) or np.any(costs <= 0):
        j = int(np.flatnonzero(~(np.isfinite(costs) & (costs > 0)))[0])
        raise OptcoverError(f"{name}: cost of column {j + 1} must be positive, got {costs[j]:g}")

    position = 2 + n
    total = values.size
    starts = np.empty(m, dtype=np.int64)
    lengths = np.empty(m, dtype=np.int64)
    for i in range(m):
        if position >= total:
            raise OptcoverError(f"{name}: file ends at row {i + 1} of {m}")
        k = values[position]
        if k != int(k) or k < 0:
            raise OptcoverError(
                f"{name}: row {i + 1}: count must be a nonnegative integer, got {k:g}"
            )
        k = int(k)
        if position + 1 + k > total:
            raise OptcoverError(f"{name}: file ends inside row {i + 1} of {m}")
        starts[i] = position + 1
        lengths[i] = k
        position += 1 + k
    if position != total:
        raise OptcoverError(f"{name}: {total - position} unexpected values after row {m}")

    offsets = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths)
    columns = values[offsets + np.arange(int(lengths.sum()))]
    rows = np.repeat(np.arange(m), lengths)
    bad = (columns != np.round(columns)) | (columns < 1) | (columns > n)
    if np.any(bad):
        first = int(np.flatnonzero(bad)[0])
        raise OptcoverError(
            f"{name}: row {rows[first] + 1}: column index {columns[first]:g} outside 1..{n}"
        )
    columns = columns.astype(np.int64) - 1
    matrix = sp.csr_array(
        (np.ones(columns.size, dtype=bool), (columns, rows)), shape=(n, m), dtype=bool
    )
    matrix.sum_duplicates()
    matrix.sort_indices()
    return matrix, costs


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True
