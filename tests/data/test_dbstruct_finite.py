"""Non-finite (NaN/inf) positions are rejected where they enter: the dbStruct reader names the file,
field and column; positions built in code (PlaceSource, DbStruct) name the array and row."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from src.data.dbstruct import FIELDS_10, DbStruct, load_dbstruct
from src.data.ground_truth import as_positions, correct_by_distance
from src.data.sources import PlaceSource, load_pitts
from src.utils.errors import DataError


def _cell(names):
    c = np.empty((len(names), 1), dtype=object)
    for i, n in enumerate(names):
        c[i, 0] = n
    return c


def _write(path, utm_db, utm_q):
    dbn = [f"d{i}.jpg" for i in range(max(utm_db.shape) if utm_db.size else 0)]
    qn = [f"q{i}.jpg" for i in range(max(utm_q.shape) if utm_q.size else 0)]
    base = dict(whichSet="test", dbImageFns=_cell(dbn), utmDb=utm_db, qImageFns=_cell(qn), utmQ=utm_q,
                numImages=float(len(dbn)), numQueries=float(len(qn)), posDistThr=25.0, posDistSqThr=625.0,
                nonTrivPosDistSqThr=100.0)
    scipy.io.savemat(path, {"dbStruct": {k: base[k] for k in FIELDS_10}})
    return dbn, qn


DB = np.array([[0.0, 0.0], [50.0, 10.0], [100.0, 0.0]])  # (N, 2)
Q = np.array([[1.0, 0.0], [99.0, 0.0]])


@pytest.mark.parametrize("field, bad, col", [("utmDb", (1, 1, np.nan), 1), ("utmQ", (0, 1, np.inf), 1),
                                             ("utmQ", (1, 0, -np.inf), 0)])
def test_load_dbstruct_rejects_non_finite_coordinates_naming_file_field_and_column(tmp_path, field, bad, col):
    db, q = DB.T.copy(), Q.T.copy()  # the file's (2, N) layout
    row, c, value = bad
    (db if field == "utmDb" else q)[row, c] = value
    mat = tmp_path / "bad_test.mat"
    _write(mat, db, q)
    with pytest.raises(DataError) as e:
        load_dbstruct(mat)
    msg = str(e.value)
    assert str(mat) in msg and f"field {field}: 1 non-finite coordinates" in msg and f"column {col}" in msg
    assert "\n" not in msg


def test_load_dbstruct_non_finite_in_transposed_file_counts_rows(tmp_path):
    db = DB.copy()
    db[[0, 2], 1] = np.nan
    mat = tmp_path / "nx2.mat"
    _write(mat, db, Q.T.copy())  # utmDb saved (N, 2), as the reader tolerates
    with pytest.raises(DataError, match=r"field utmDb: 2 non-finite coordinates .*first at row 0"):
        load_dbstruct(mat)


def test_load_pitts_rejects_nan_before_any_evaluation(tmp_path):
    db = DB.T.copy()
    db[0, 1] = np.nan
    (tmp_path / "datasets").mkdir()
    (tmp_path / "queries_real").mkdir()
    mat = tmp_path / "datasets" / "bad_test.mat"
    dbn, qn = _write(mat, db, Q.T.copy())
    for n in dbn:
        (tmp_path / n).write_bytes(b"x")
    for n in qn:
        (tmp_path / "queries_real" / n).write_bytes(b"x")
    with pytest.raises(DataError, match=r"bad_test\.mat: field utmDb: 1 non-finite coordinates"):
        load_pitts(mat, tmp_path)
    _write(mat, DB.T.copy(), Q.T.copy())  # the same file with finite positions loads
    assert load_pitts(mat, tmp_path).num_db == 3


def test_positions_built_in_code_must_be_finite():
    q = Q.copy()
    q[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"t: utm_q: 1 of 2 positions are not finite .*row 1"):
        PlaceSource("t", ["a", "b", "c"], ["q1", "q2"], DB, q)
    with pytest.raises(ValueError, match=r"DbStruct.utm_db: 1 of 3 .*row 2"):
        DbStruct("test", ["a", "b", "c"], np.r_[DB[:2], [[np.inf, 0.0]]], ["q1", "q2"], Q)
    with pytest.raises(ValueError, match="not finite"):
        as_positions([np.nan, 1.0])
    # positions unknown on purpose (folder search masks them) still pass where asked for
    assert np.isnan(as_positions(q, finite=False)).sum() == 1
    hit = correct_by_distance(np.array([[0], [2]]), DB, q, 25.0)
    assert hit.tolist() == [[True], [False]]


def _write_fields(path, **over):
    dbn, qn = [f"d{i}.jpg" for i in range(len(DB))], [f"q{i}.jpg" for i in range(len(Q))]
    base = dict(whichSet="test", dbImageFns=_cell(dbn), utmDb=DB.T.copy(), qImageFns=_cell(qn), utmQ=Q.T.copy(),
                numImages=float(len(dbn)), numQueries=float(len(qn)), posDistThr=25.0, posDistSqThr=625.0,
                nonTrivPosDistSqThr=100.0)
    base.update(over)
    scipy.io.savemat(path, {"dbStruct": {k: base[k] for k in FIELDS_10}})


@pytest.mark.parametrize("field", ["posDistThr", "posDistSqThr", "nonTrivPosDistSqThr"])
@pytest.mark.parametrize("value, shown", [(np.nan, "nan"), (-25.0, "-25"), (0.0, "0"), (np.inf, "inf")])
def test_load_dbstruct_rejects_threshold_not_finite_positive(tmp_path, field, value, shown):
    """A NaN/0/negative radius matched nothing (Recall 0 for every model, NaN training radius), silently."""
    mat = tmp_path / "thr_test.mat"
    _write_fields(mat, **{field: value})
    with pytest.raises(DataError) as e:
        load_dbstruct(mat)
    msg = str(e.value)
    assert str(mat) in msg and f"field {field} must be a positive number, got {shown}" in msg
    assert "\n" not in msg


@pytest.mark.parametrize("field, value", [("numImages", 2.7), ("numQueries", 2.5), ("numImages", -3.0),
                                          ("numQueries", np.nan)])
def test_load_dbstruct_rejects_counts_that_are_not_whole_numbers(tmp_path, field, value):
    mat = tmp_path / "count_test.mat"
    _write_fields(mat, **{field: value})
    with pytest.raises(DataError, match=f"field {field} must be a whole number >= 0, got {value:g}"):
        load_dbstruct(mat)


def test_load_dbstruct_accepts_valid_thresholds_and_integer_counts(tmp_path):
    mat = tmp_path / "ok_test.mat"
    _write_fields(mat, numImages=np.int32(3), numQueries=2.0, posDistThr=10.5)
    db = load_dbstruct(mat)
    assert (db.num_images, db.num_queries, db.pos_dist_thr, db.pos_dist_sq_thr) == (3, 2, 10.5, 625.0)
