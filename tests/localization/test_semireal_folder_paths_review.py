"""Review (paths): ``src.localize recording=<folder>``.

* A run that failed on a later log had already replaced the earlier logs' ``<name>/ablation.json`` (each
  run_recording call committed its own files) while ``ablation_all.json`` kept the previous run's: a mixed set.
* ``find_recordings`` (``Path.rglob``) did not descend into symlinked sub-folders on Python 3.11: their logs were
  silently left out of the mean table."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import src.localization.semireal as sr
from src.fusion.kalman import FusionConfig
from src.utils.errors import DataError


def _fake_run_recording(bad: set[str]):
    """Stands in for the PDR + ablation of one log (as run_recording: it writes ablation.json when given an
    output folder); a log named in ``bad`` fails as a damaged log does."""

    def one_log(f, out, *a, seeds=1, **k):
        if Path(f).name in bad:
            raise DataError(f, "1 ACCE lines have fewer than 5 fields")
        rep = {"name": Path(f).stem, "main": {"seeds": list(range(seeds))},
               "sweep": {"0.7": {"methods": {m: {"p75_mean": 1.0 + seeds} for m in
                                             ("PDR", "MDR-PDR", sr.DEFAULT_METHOD)}}}}
        if out is not None:
            from src.utils.io import atomic_write_json

            atomic_write_json(Path(out) / "ablation.json", {**rep, "json": str(Path(out) / "ablation.json")})
        return rep

    return one_log


def _run(logs: Path, out: Path, seeds: int):
    return sr.run_folder(logs, out, FusionConfig(), sr.SimConfig(), seeds=seeds, ps=[0.7], oracle=False)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_folder_run_failing_on_a_later_log_leaves_the_previous_set_whole(tmp_path, monkeypatch):
    logs, out = tmp_path / "L", tmp_path / "out"
    logs.mkdir()
    (logs / "a.txt").write_text("x")
    monkeypatch.setattr(sr, "run_recording", _fake_run_recording({"z.txt"}))
    _run(logs, out, seeds=1)
    before = _tree(out)
    assert sorted(before) == ["a/ablation.json", "ablation_all.json"]
    (logs / "b.txt").write_text("x")
    (logs / "z.txt").write_text("damaged")          # sorted after a.txt and b.txt
    with pytest.raises(DataError, match="z.txt: 1 ACCE lines"):
        _run(logs, out, seeds=2)
    assert _tree(out) == before                     # a/ablation.json is run 1's, as ablation_all.json
    assert sorted(p.name for p in out.iterdir()) == ["a", "ablation_all.json"]   # no b/, no temporaries
    (logs / "z.txt").unlink()
    rep = _run(logs, out, seeds=2)                  # a run that succeeds replaces the whole set
    after = {k: json.loads(v) for k, v in _tree(out).items()}
    assert sorted(after) == ["a/ablation.json", "ablation_all.json", "b/ablation.json"]
    assert after["ablation_all.json"]["seeds"] == 2 and after["ablation_all.json"] == json.loads(json.dumps(rep))
    assert after["a/ablation.json"]["main"]["seeds"] == [0, 1] == after["b/ablation.json"]["main"]["seeds"]
    assert after["b/ablation.json"]["json"] == str(out / "b" / "ablation.json")


def test_find_recordings_follows_symlinked_subfolders_once_each(tmp_path):
    imu = tmp_path / "imu" / "mr"
    imu.mkdir(parents=True)
    for name in ("a,1 é.txt", "b.txt"):
        (imu / name).write_text("x")
    logs = tmp_path / "L"
    (logs / "real").mkdir(parents=True)
    (logs / "a.txt").write_text("x")
    (logs / "real" / "c.csv").write_text("x")
    (logs / "phone").symlink_to("../imu/mr")        # the phone's folder, linked in
    (logs / "phone2").symlink_to("../imu/mr")       # the same folder twice: read once, under the first link
    (logs / "aaa").symlink_to("real")               # a link to a sub-folder also read as itself
    (logs / "real" / "loop").symlink_to("..")       # a loop
    files = sr.find_recordings(logs)
    assert [f.relative_to(logs).as_posix() for f in files] == ["phone/a,1 é.txt", "a.txt", "phone/b.txt",
                                                                "real/c.csv"]
    assert sr.log_names(logs, files) == ["a,1 é", "a", "b", "c"]


def test_find_recordings_names_a_subfolder_it_cannot_read(tmp_path, monkeypatch):
    """A sub-folder os.walk cannot list (no permission) is one DataError naming it, not a log silently left out."""
    logs = tmp_path / "L"
    (logs / "locked").mkdir(parents=True)
    (logs / "a.txt").write_text("x")
    real_scandir = os.scandir

    def scandir(path="."):
        if os.fspath(path).endswith("locked"):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    monkeypatch.setattr(os, "scandir", scandir)
    with pytest.raises(DataError, match=r"locked: cannot read this folder \(Permission denied\)$"):
        sr.find_recordings(logs)
