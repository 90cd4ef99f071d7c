"""Review round 9: a dbStruct whose name lists are MATLAB char matrices (space-padded rows)."""
from __future__ import annotations

import numpy as np
import scipy.io

from src.data.dbstruct import load_dbstruct
from src.data.sources import load_pitts

DB = ["000/000000_pitch1_yaw1.jpg", "000/000000_pitch1_yaw10.jpg"]
Q = ["000/000100_pitch1_yaw1.jpg"]


def _write(path, db, q):
    """scipy saves a Python list of names of different lengths as a space-padded char matrix."""
    scipy.io.savemat(path, {"dbStruct": {
        "whichSet": "test", "dbImageFns": db, "utmDb": np.array([[585000.0, 585000.0], [4477000.0, 4477000.0]]),
        "qImageFns": q, "utmQ": np.array([[585010.0], [4477000.0]]), "numImages": float(len(db)),
        "numQueries": float(len(q)), "posDistThr": 25.0, "posDistSqThr": 625.0, "nonTrivPosDistSqThr": 100.0}})


def test_char_matrix_names_lose_their_space_pad(tmp_path):
    _write(tmp_path / "s.mat", DB, Q)
    raw = scipy.io.loadmat(tmp_path / "s.mat")["dbStruct"]["dbImageFns"].item()
    assert raw.dtype.kind == "U" and raw[0].endswith(" ")          # the file really holds the pad
    s = load_dbstruct(tmp_path / "s.mat")
    assert s.db_image_fns == DB and s.q_image_fns == Q and s.which_set == "test"


def test_char_matrix_dbstruct_finds_its_images(tmp_path):
    for n in DB:
        (tmp_path / n).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / n).touch()
    for n in Q:
        (tmp_path / "queries_real" / n).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "queries_real" / n).touch()
    _write(tmp_path / "s.mat", DB, Q)
    src = load_pitts(tmp_path / "s.mat", tmp_path)                  # check_files=True: no "not found"
    assert [str(p) for p in src.db_paths] == [str(tmp_path / n) for n in DB]

