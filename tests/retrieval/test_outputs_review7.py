"""Review 7: ``src.retrieve``, the PDR folder mode and ``src.evaluate`` replace their outputs as one set: a
write that fails part-way (the file-size limit, a folder where a file goes) keeps the previous run's
complete set, and the error is one line naming the file."""
from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from src.pdr.config import PDRConfig
from src.pdr.folder import run_folder
from src.retrieval.folder_search import retrieve_folders
from src.utils.errors import DataError
from tests.retrieval.test_retrieve_index import ScaledColour
from tests.training.test_eval_job_review import _evaluate, stubbed  # noqa: F401 - the fixture
from tests.utils.test_io_review7 import file_size_limit

REPO = Path(__file__).resolve().parents[2]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _folders(tmp_path):
    db, q = tmp_path / "db", tmp_path / "q"
    db.mkdir(), q.mkdir()
    for i, c in enumerate([(200, 0, 0), (0, 200, 0), (0, 0, 200)]):
        Image.new("RGB", (16, 12), c).save(db / f"d{i}.png")
        Image.new("RGB", (16, 12), c).save(q / f"q{i}.png")
    (db / "pos.csv").write_text("name,east,north\nd0.png,0,0\nd1.png,100,0\nd2.png,200,0\n")
    (q / "pos.csv").write_text("name,east,north\nq0.png,0,0\nq1.png,100,0\nq2.png,200,0\n")
    return db, q


def _retrieve(db, q, out, k=2, **kw):
    return retrieve_folders(ScaledColour(), db, q, k=k, output_dir=out, image_size=(12, 16), progress=False,
                            recall_ns=(1,), cache_dir=out.parent / "cache", log=lambda s: None, **kw)


def test_retrieve_failing_part_way_keeps_the_previous_set(tmp_path):
    db, q = _folders(tmp_path)
    out = tmp_path / "out"
    _retrieve(db, q, out)  # grids, CSV, JSON
    before = _snapshot(out)
    assert sorted(before) == ["grids/q0.png", "grids/q1.png", "grids/q2.png", "retrieval.csv", "retrieval.json"]
    _retrieve(db, q, out, grids=False)  # the index cache is written now, not under the limit below
    _retrieve(db, q, out)
    before = _snapshot(out)
    csv_size = len(before["retrieval.csv"])
    assert csv_size < len(before["retrieval.json"])
    # the CSV fits, the JSON does not: previously the grids were deleted and the CSV replaced first
    with file_size_limit(csv_size + 16), pytest.raises(DataError) as e:
        _retrieve(db, q, out, grids=False, k=1)
    assert str(e.value) == f"{out / 'retrieval.json'}: cannot write (File too large)"
    assert _snapshot(out) == before
    assert sorted(p.name for p in out.iterdir()) == ["grids", "retrieval.csv", "retrieval.json"]  # no temporaries


def test_retrieve_without_grids_removes_only_the_old_grids(tmp_path):
    db, q = _folders(tmp_path)
    out = tmp_path / "out"
    _retrieve(db, q, out)
    (out / "grids" / "notes.txt").write_text("mine")
    rep = _retrieve(db, q, out, grids=False)
    assert "grids" not in rep and sorted(p.name for p in (out / "grids").iterdir()) == ["notes.txt"]
    (out / "grids" / "notes.txt").unlink()
    _retrieve(db, q, out)
    _retrieve(db, q, out, grids=False)
    assert sorted(p.name for p in out.iterdir()) == ["retrieval.csv", "retrieval.json"]  # the empty folder too


def _walks(tmp_path):
    """The IPIN excerpt with a second POSI point inside its span: ground truth to score, so an error CDF."""
    folder = tmp_path / "walks"
    folder.mkdir()
    text = (REPO / "tests" / "fixtures" / "imu" / "ipin_excerpt.txt").read_text()
    (folder / "IPIN2023_T3_TrainingTrial01_repetition01.txt").write_text(
        text + "POSI;62.2;2;49.461326433032;11.110974442580;0;100\n")
    return folder


def test_pdr_folder_failing_part_way_keeps_the_previous_set(tmp_path):
    folder, out = _walks(tmp_path), tmp_path / "out"
    run_folder(folder, PDRConfig(), out)
    before = _snapshot(out)
    assert sorted(before) == ["pdr_folder.json", "pdr_folder.md", "pdr_folder_cdf.png"]
    # the table and the JSON fit, the figure does not: previously the two were replaced before it failed
    limit = max(len(before["pdr_folder.json"]), len(before["pdr_folder.md"])) + 4096
    assert limit < len(before["pdr_folder_cdf.png"])
    with file_size_limit(limit), pytest.raises(DataError) as e:
        run_folder(folder, PDRConfig(declination_deg=30.0), out)
    assert str(e.value) == f"{out / 'pdr_folder_cdf.png'}: cannot write (File too large)"
    assert _snapshot(out) == before and sorted(p.name for p in out.iterdir()) == sorted(before)


def test_pdr_folder_a_folder_in_place_of_the_figure_keeps_the_tables(tmp_path):
    folder, out = _walks(tmp_path), tmp_path / "out"
    run_folder(folder, PDRConfig(), out, plot=False)
    (out / "pdr_folder_cdf.png").mkdir()
    (out / "pdr_folder_cdf.png" / "mine.txt").write_text("")
    before = _snapshot(out)
    with pytest.raises(DataError, match=r"pdr_folder_cdf\.png: is a folder"):
        run_folder(folder, PDRConfig(declination_deg=30.0), out)
    assert _snapshot(out) == before
    run_folder(folder, PDRConfig(declination_deg=30.0), out, plot=False)  # no figure: the folder is not one
    assert (out / "pdr_folder_cdf.png" / "mine.txt").exists()


def test_pdr_folder_without_a_figure_removes_the_old_one(tmp_path):
    folder, out = _walks(tmp_path), tmp_path / "out"
    run_folder(folder, PDRConfig(), out)
    run_folder(folder, PDRConfig(), out, plot=False)
    assert sorted(p.name for p in out.iterdir()) == ["pdr_folder.json", "pdr_folder.md"]


def test_evaluate_failing_part_way_keeps_the_previous_results(tmp_path, stubbed):  # noqa: F811
    _evaluate(tmp_path, ["image_size=[48,64]"])
    old = (tmp_path / "res.json").read_bytes()
    (tmp_path / "res.md").unlink()
    (tmp_path / "res.md").mkdir()  # the table cannot be written: previously the JSON was replaced first
    with pytest.raises(DataError, match=r"res\.md: is a folder"):
        _evaluate(tmp_path, ["image_size=[48,64]", "pca_dim=8"])
    assert (tmp_path / "res.json").read_bytes() == old
