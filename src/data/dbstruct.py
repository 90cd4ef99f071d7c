"""NetVLAD ``dbStruct`` .mat files (Pittsburgh 30k/250k, Tokyo 24/7, TokyoTM).

The files hold one MATLAB struct ``dbStruct``. The NetVLAD reference code reads its fields by
position; this reader reads them **by name** (a file whose fields are renamed is rejected with the
names it has), in this layout:

=====  ======================  ===========================================
 pos    10-field (Pitts, 24/7)  12-field (TokyoTM)
=====  ======================  ===========================================
 0      whichSet                whichSet
 1      dbImageFns (cell N)     dbImageFns
 2      utmDb (2 x N)           utmDb
 3      qImageFns (cell M)      dbTimeStamp (1 x N)
 4      utmQ (2 x M)            qImageFns
 5      numImages               utmQ
 6      numQueries              qTimeStamp (1 x M)
 7      posDistThr (25)         numImages
 8      posDistSqThr (625)      numQueries
 9      nonTrivPosDistSqThr     posDistThr, posDistSqThr, nonTrivPosDistSqThr
=====  ======================  ===========================================

Inside the project UTM coordinates are ``(N, 2)`` arrays (easting, northing); the file stores
them transposed (2 x N), as the originals do.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io

from src.data.ground_truth import as_positions
from src.utils.errors import DataError
from src.utils.io import atomic_path

FIELDS_10 = ("whichSet", "dbImageFns", "utmDb", "qImageFns", "utmQ", "numImages", "numQueries",
             "posDistThr", "posDistSqThr", "nonTrivPosDistSqThr")
FIELDS_12 = ("whichSet", "dbImageFns", "utmDb", "dbTimeStamp", "qImageFns", "utmQ", "qTimeStamp",
             "numImages", "numQueries", "posDistThr", "posDistSqThr", "nonTrivPosDistSqThr")
EXPECTED = "a MATLAB struct 'dbStruct' with 10 fields (whichSet, dbImageFns, utmDb, qImageFns, utmQ, " \
           "numImages, numQueries, posDistThr, posDistSqThr, nonTrivPosDistSqThr) or TokyoTM's 12"


@dataclass
class DbStruct:
    """In-memory form of a NetVLAD ``dbStruct``; ``utm_db``/``utm_q`` are ``(N, 2)``."""

    which_set: str
    db_image_fns: list[str]
    utm_db: np.ndarray
    q_image_fns: list[str]
    utm_q: np.ndarray
    pos_dist_thr: float = 25.0
    pos_dist_sq_thr: float = 625.0
    non_triv_pos_dist_sq_thr: float = 100.0
    db_time_stamp: np.ndarray | None = None
    q_time_stamp: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.utm_db = as_positions(self.utm_db, "DbStruct.utm_db")
        self.utm_q = as_positions(self.utm_q, "DbStruct.utm_q")
        if len(self.db_image_fns) != len(self.utm_db):
            raise ValueError(f"{len(self.db_image_fns)} database names but {len(self.utm_db)} positions")
        if len(self.q_image_fns) != len(self.utm_q):
            raise ValueError(f"{len(self.q_image_fns)} query names but {len(self.utm_q)} positions")

    @property
    def num_images(self) -> int:
        return len(self.db_image_fns)

    @property
    def num_queries(self) -> int:
        return len(self.q_image_fns)

    @property
    def is_tokyotm(self) -> bool:
        return self.db_time_stamp is not None or self.q_time_stamp is not None


def _names(cell: np.ndarray) -> list[str]:
    out = []
    for item in np.asarray(cell, dtype=object).ravel():
        while isinstance(item, np.ndarray):
            item = item.ravel()[0] if item.size else ""
        out.append(str(item))
    return out


def _utm(arr: np.ndarray, n: int, path: Path, field: str) -> np.ndarray:
    try:
        a = np.asarray(arr, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(path, f"field {field} must hold numbers (easting, northing), got "
                              f"{np.asarray(arr).dtype} values") from None
    if a.size == 0 and n == 0:
        return np.zeros((0, 2))
    if a.shape == (2, n):
        out, axis = a.T.copy(), "column"
    elif a.shape == (n, 2):  # tolerate files saved transposed
        out, axis = a.copy(), "row"
    else:
        raise DataError(path, f"field {field} has shape {a.shape}, expected (2, {n})")
    bad = ~np.isfinite(out).all(1)
    if bad.any():
        raise DataError(path, f"field {field}: {int(bad.sum())} non-finite coordinates (NaN/inf; first at "
                              f"{axis} {int(np.argmax(bad))})")
    return out


FIELDS_10 = ("whichSet", "dbImageFns", "utmDb", "qImageFns", "utmQ", "numImages", "numQueries", "posDistThr",
             "posDistSqThr", "nonTrivPosDistSqThr")
FIELDS_12 = ("whichSet", "dbImageFns", "utmDb", "dbTimeStamp", "qImageFns", "utmQ", "qTimeStamp", "numImages",
             "numQueries", "posDistThr", "posDistSqThr", "nonTrivPosDistSqThr")


def _field_names(cell, path: Path, field: str) -> list[str]:
    """A cell array of strings (or a char array), checked item by item. The rows of a char array
    (what MATLAB ``char(...)`` and scipy's ``savemat`` of a list of names write) are right-padded with
    spaces to one length: the pad is dropped, as MATLAB ``cellstr`` does."""
    padded = np.asarray(cell).dtype.kind in "US"
    arr = np.asarray(cell, dtype=object)
    out = []
    for item in arr.ravel():
        while isinstance(item, np.ndarray) and item.dtype == object:
            item = item.ravel()[0] if item.size else ""
        if isinstance(item, np.ndarray):
            if item.dtype.kind not in "US":
                raise DataError(path, f"field {field} holds {item.dtype} values, expected image names (strings)")
            item = item.ravel()[0] if item.size else ""
        if not isinstance(item, str):
            raise DataError(path, f"field {field} holds {type(item).__name__} values, expected image names (strings)")
        out.append(item.rstrip(" ") if padded else item)
    return out


def _field_scalar(v, path: Path, field: str) -> float:
    a = np.asarray(v)
    if a.size != 1 or a.dtype.kind not in "iuf":
        raise DataError(path, f"field {field} must be one number (got {a.dtype} of shape {a.shape})")
    return float(a.ravel()[0])


def _field_positive(v, path: Path, field: str) -> float:
    """A distance threshold: one finite number > 0 (NaN/0/negative would match nothing, silently)."""
    x = _field_scalar(v, path, field)
    if not np.isfinite(x) or x <= 0:
        raise DataError(path, f"field {field} must be a positive number, got {x:g}")
    return x


def _field_count(v, path: Path, field: str) -> int:
    """A count: one finite whole number >= 0 (2.7 is not cut to 2)."""
    x = _field_scalar(v, path, field)
    if not np.isfinite(x) or x < 0 or x != int(x):
        raise DataError(path, f"field {field} must be a whole number >= 0, got {x:g}")
    return int(x)


def _field_vector(v, path: Path, field: str, n: int) -> np.ndarray:
    a = np.asarray(v)
    if a.dtype.kind not in "iuf" or a.size != n:
        raise DataError(path, f"field {field} must hold {n} numbers (got {a.dtype} of shape {a.shape})")
    return a.astype(np.float64).ravel()


def load_dbstruct(path: str | Path) -> DbStruct:
    """Read a NetVLAD dbStruct .mat (10 fields, or TokyoTM's 12)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "dbStruct .mat file not found", EXPECTED)
    try:
        mat = scipy.io.loadmat(str(path))
    except Exception as exc:  # scipy raises several types for corrupt files
        raise DataError(path, f"not a readable MATLAB .mat file ({type(exc).__name__}: {exc})") from None
    if "dbStruct" not in mat:
        keys = [k for k in mat if not k.startswith("__")]
        raise DataError(path, f"no variable 'dbStruct' (found {keys})", EXPECTED)
    st = mat["dbStruct"]
    names = st.dtype.names
    if names is None or st.size != 1:
        raise DataError(path, "'dbStruct' is not a 1x1 struct", EXPECTED)
    fields = dict(zip(names, st.item()))
    required = FIELDS_12 if ("dbTimeStamp" in fields or "qTimeStamp" in fields) else FIELDS_10
    missing = [k for k in required if k not in fields]
    if missing:
        raise DataError(path, f"dbStruct lacks field {missing[0]!r}"
                              f"{f' (and {len(missing) - 1} more)' if len(missing) > 1 else ''}; "
                              f"it has {list(names)}", EXPECTED)
    db_names = _field_names(fields["dbImageFns"], path, "dbImageFns")
    q_names = _field_names(fields["qImageFns"], path, "qImageFns")
    which = _field_names(fields["whichSet"], path, "whichSet") if np.size(fields["whichSet"]) else [""]
    dbts = qts = None
    if required is FIELDS_12:
        dbts = _field_vector(fields["dbTimeStamp"], path, "dbTimeStamp", len(db_names))
        qts = _field_vector(fields["qTimeStamp"], path, "qTimeStamp", len(q_names))
    try:
        db = DbStruct(
            which_set=which[0] if which else "",
            db_image_fns=db_names,
            utm_db=_utm(fields["utmDb"], len(db_names), path, "utmDb"),
            q_image_fns=q_names,
            utm_q=_utm(fields["utmQ"], len(q_names), path, "utmQ"),
            pos_dist_thr=_field_positive(fields["posDistThr"], path, "posDistThr"),
            pos_dist_sq_thr=_field_positive(fields["posDistSqThr"], path, "posDistSqThr"),
            non_triv_pos_dist_sq_thr=_field_positive(fields["nonTrivPosDistSqThr"], path, "nonTrivPosDistSqThr"),
            db_time_stamp=dbts,
            q_time_stamp=qts,
        )
    except (ValueError, IndexError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(path, f"malformed dbStruct: {exc}") from None
    n_img = _field_count(fields["numImages"], path, "numImages")
    n_q = _field_count(fields["numQueries"], path, "numQueries")
    if n_img != db.num_images or n_q != db.num_queries:
        raise DataError(path, f"numImages/numQueries = {n_img}/{n_q} but the lists hold "
                              f"{db.num_images}/{db.num_queries} names")
    return db


def _cell(names: list[str]) -> np.ndarray:
    cell = np.empty((len(names), 1), dtype=object)
    for i, n in enumerate(names):
        cell[i, 0] = n
    return cell


def save_dbstruct(db: DbStruct, path: str | Path) -> None:
    """Write ``db`` as a NetVLAD dbStruct .mat, fields in the original order (atomic)."""
    base = {
        "whichSet": db.which_set,
        "dbImageFns": _cell(db.db_image_fns),
        "utmDb": db.utm_db.T.astype(np.float64),
        "qImageFns": _cell(db.q_image_fns),
        "utmQ": db.utm_q.T.astype(np.float64),
        "numImages": float(db.num_images),
        "numQueries": float(db.num_queries),
        "posDistThr": float(db.pos_dist_thr),
        "posDistSqThr": float(db.pos_dist_sq_thr),
        "nonTrivPosDistSqThr": float(db.non_triv_pos_dist_sq_thr),
    }
    if db.is_tokyotm:
        dbts = np.zeros(db.num_images) if db.db_time_stamp is None else db.db_time_stamp
        qts = np.zeros(db.num_queries) if db.q_time_stamp is None else db.q_time_stamp
        base["dbTimeStamp"] = np.asarray(dbts, dtype=np.float64).reshape(1, -1)
        base["qTimeStamp"] = np.asarray(qts, dtype=np.float64).reshape(1, -1)
        order = FIELDS_12
    else:
        order = FIELDS_10
    struct = {k: base[k] for k in order}
    with atomic_path(path, suffix=".mat") as tmp:
        scipy.io.savemat(str(tmp), {"dbStruct": struct}, do_compression=True)
