"""NetVLAD ``dbStruct`` .mat files (Pittsburgh 30k/250k, Tokyo 24/7, TokyoTM).

The files hold one MATLAB struct ``dbStruct`` whose fields are read **by position**, as the
NetVLAD reference code does:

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
        self.utm_db = np.asarray(self.utm_db, dtype=np.float64).reshape(-1, 2)
        self.utm_q = np.asarray(self.utm_q, dtype=np.float64).reshape(-1, 2)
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
    a = np.asarray(arr, dtype=np.float64)
    if a.size == 0 and n == 0:
        return np.zeros((0, 2))
    if a.shape == (2, n):
        return a.T.copy()
    if a.shape == (n, 2):  # tolerate files saved transposed
        return a.copy()
    raise DataError(path, f"field {field} has shape {a.shape}, expected (2, {n})")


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
    try:
        f = mat["dbStruct"].item()
    except Exception:
        raise DataError(path, "'dbStruct' is not a 1x1 struct", EXPECTED) from None
    if len(f) == 10:
        which, dbf, utmdb, qf, utmq, _ni, _nq, thr, sqthr, ntthr = f
        dbts = qts = None
    elif len(f) == 12:
        which, dbf, utmdb, dbts, qf, utmq, qts, _ni, _nq, thr, sqthr, ntthr = f
        dbts = np.asarray(dbts, dtype=np.float64).ravel()
        qts = np.asarray(qts, dtype=np.float64).ravel()
    else:
        raise DataError(path, f"dbStruct has {len(f)} fields", EXPECTED)
    db_names, q_names = _names(dbf), _names(qf)
    try:
        db = DbStruct(
            which_set=_names(which)[0] if np.size(which) else "",
            db_image_fns=db_names,
            utm_db=_utm(utmdb, len(db_names), path, "utmDb"),
            q_image_fns=q_names,
            utm_q=_utm(utmq, len(q_names), path, "utmQ"),
            pos_dist_thr=float(np.asarray(thr).ravel()[0]),
            pos_dist_sq_thr=float(np.asarray(sqthr).ravel()[0]),
            non_triv_pos_dist_sq_thr=float(np.asarray(ntthr).ravel()[0]),
            db_time_stamp=dbts,
            q_time_stamp=qts,
        )
    except (ValueError, IndexError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(path, f"malformed dbStruct: {exc}") from None
    n_img, n_q = int(np.asarray(_ni).ravel()[0]), int(np.asarray(_nq).ravel()[0])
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
