"""Folder mode with on_error=skip: the Recall@N base is the positioned queries that could be read; a
positioned query that is not an image is counted as skipped, and an @UTM name with NaN/inf is an error."""
from __future__ import annotations

import pytest
from PIL import Image

from src.retrieval.folder_search import retrieve_folders
from src.retrieve import recall_line
from src.utils.errors import DataError
from tests.retrieval.test_retrieve_index import ScaledColour


def test_recall_base_excludes_unreadable_queries(tmp_path):
    db, q = tmp_path / "db", tmp_path / "q"
    db.mkdir(), q.mkdir()
    for i, c in enumerate([(200, 0, 0), (0, 200, 0)]):
        Image.new("RGB", (16, 12), c).save(db / f"d{i}.png")
        Image.new("RGB", (16, 12), c).save(q / f"q{i}.png")
    (q / "q2.png").write_bytes(b"not an image")
    (db / "pos.csv").write_text("name,east,north\nd0.png,0,0\nd1.png,100,0\n")
    (q / "pos.csv").write_text("name,east,north\nq0.png,0,0\nq1.png,100,0\nq2.png,0,0\n")
    rep = retrieve_folders(ScaledColour(), db, q, k=1, output_dir=tmp_path / "out", image_size=(12, 16),
                           progress=False, on_error="skip", recall_ns=(1,), grids=False, log=lambda s: None)
    assert rep["recall"] == {"R@1": 100.0}
    assert (rep["num_queries"], rep["num_queries_with_position"], rep["num_queries_scored"]) == (3, 3, 2)
    assert recall_line(rep) == "Recall@N (2 queries with a position, 1 unreadable skipped, 25 m): R@1 100.0"
    (q / "q2.png").unlink()
    (q / "pos.csv").write_text("name,east,north\nq0.png,0,0\nq1.png,100,0\n")
    rep = retrieve_folders(ScaledColour(), db, q, k=1, output_dir=tmp_path / "out", image_size=(12, 16),
                           progress=False, recall_ns=(1,), grids=False, log=lambda s: None)
    assert recall_line(rep) == "Recall@N (2 queries with a position, 25 m): R@1 100.0"


def test_query_named_with_nan_utm_is_an_error_naming_it(tmp_path):
    db, q = tmp_path / "db", tmp_path / "q"
    db.mkdir(), q.mkdir()
    Image.new("RGB", (8, 8)).save(db / "@100@200@17@S@.jpg")
    Image.new("RGB", (8, 8)).save(q / "@nan@inf@17@S@.jpg")
    with pytest.raises(DataError, match=r"q/@nan@inf@17@S@\.jpg: @UTM file name: easting/northing \(nan, inf\)"):
        retrieve_folders(ScaledColour(), db, q, k=1, output_dir=tmp_path / "out", image_size=(8, 8),
                         progress=False, log=lambda s: None)
