"""torsion.fileio.write_csv_rows against numpy.savetxt (the second method): the same text."""

import io

import numpy as np
import pytest

from torsion.fileio import CSV_BLOCK_VALUES, write_csv_rows


def _savetxt(matrix, fmt):
    buffer = io.StringIO()
    np.savetxt(buffer, matrix, delimiter=",", fmt=fmt)
    return buffer.getvalue()


@pytest.mark.parametrize("fmt", ["%.9g", "%.17g", "%.6f"])
def test_same_text_as_savetxt(fmt):
    rng = np.random.default_rng(7)
    block = CSV_BLOCK_VALUES // 5
    rows = 2 * block + 17  # three blocks, the last one partial
    matrix = rng.normal(scale=1e3, size=(rows, 5))
    matrix[3, 1], matrix[block, 0], matrix[-1, 4] = np.nan, np.inf, -np.inf
    matrix[5] = [0.0, -0.0, 1e-300, 1e300, 123456789.123456789]
    buffer = io.StringIO()
    write_csv_rows(buffer, matrix, fmt)
    assert buffer.getvalue() == _savetxt(matrix, fmt)


def test_one_column_and_empty():
    column = np.linspace(0.0, 1.0, 11)
    buffer = io.StringIO()
    write_csv_rows(buffer, column, "%.9g")
    assert buffer.getvalue() == _savetxt(column, "%.9g")
    buffer = io.StringIO()
    write_csv_rows(buffer, np.empty((0, 3)))
    assert buffer.getvalue() == ""


def test_integers_and_wide_rows_as_savetxt():
    ints = np.arange(-50, 50).reshape(20, 5) * (2**53 + 1)
    buffer = io.StringIO()
    write_csv_rows(buffer, ints, "%d")
    assert buffer.getvalue() == _savetxt(ints, "%d")
    wide = np.random.default_rng(3).normal(size=(7, 3 * CSV_BLOCK_VALUES // 2))  # a row a block
    buffer = io.StringIO()
    write_csv_rows(buffer, wide, "%.9g")
    assert buffer.getvalue() == _savetxt(wide, "%.9g")


def test_bad_shapes_and_complex_refused():
    with pytest.raises(ValueError, match="1-D or 2-D"):
        write_csv_rows(io.StringIO(), np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match="1-D or 2-D"):
        write_csv_rows(io.StringIO(), np.float64(1.0))
    with pytest.raises(ValueError, match="complex"):
        write_csv_rows(io.StringIO(), np.ones(3) * (1 + 2j))
