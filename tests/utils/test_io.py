"""Atomic writes keep modes, follow symlinks, work for long names and catch writers that rename."""
from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from src.utils import io
from src.utils.io import atomic_path, atomic_write_text, atomic_write_with


def _mode(p):
    return stat.S_IMODE(p.stat().st_mode)


@pytest.mark.parametrize("mode", [0o600, 0o755, 0o640])
def test_rewriting_a_file_keeps_its_mode(tmp_path, mode):
    p = tmp_path / "f.json"
    p.write_text("{}")
    os.chmod(p, mode)
    atomic_write_text(p, '{"a": 1}')
    assert _mode(p) == mode and p.read_text() == '{"a": 1}'


def test_a_new_file_gets_the_umask_default(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "new.txt", "x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "new.txt") == 0o640


def test_reading_the_umask_does_not_change_it(monkeypatch):
    if not os.path.exists("/proc/self/status"):
        pytest.skip("no /proc")
    mask = os.umask(0o022)
    os.umask(mask)

    def no_umask(_):
        raise AssertionError("os.umask called (changes the umask for other threads meanwhile)")

    monkeypatch.setattr(io.os, "umask", no_umask)
    assert io._umask() == mask


def test_writing_to_a_symlink_writes_through_to_its_target(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.txt", "real.txt"]


def test_a_name_near_the_length_limit_works_and_keeps_its_suffix(tmp_path):
    long = tmp_path / ("a" * 245 + ".json")  # 250 bytes: a plain write works
    seen = []
    with atomic_path(long) as tmp:
        seen.append(tmp.name)
        tmp.write_text("x")
    assert long.read_text() == "x" and seen[0].startswith(".tmp-") and seen[0].endswith(".json")
    assert [p.name for p in tmp_path.iterdir()] == [long.name]


def test_a_writer_that_appends_its_own_extension_is_an_error_not_an_empty_file(tmp_path):
    q = tmp_path / "desc"
    with pytest.raises(ValueError, match=r"desc: the writer wrote to .*\.npy"):
        atomic_write_with(q, lambda tmp: np.save(tmp, np.arange(5)))
    assert list(tmp_path.iterdir()) == []  # no empty target, no stray temp file
    q.write_bytes(b"old")
    with pytest.raises(ValueError):
        atomic_write_with(q, lambda tmp: np.save(tmp, np.arange(5)))
    assert q.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["desc"]
    atomic_write_with(tmp_path / "d.npy", lambda tmp: np.save(tmp, np.arange(5)))  # with the suffix: fine
    assert np.load(tmp_path / "d.npy").tolist() == [0, 1, 2, 3, 4]


def test_a_writer_that_raises_half_way_leaves_the_old_file_and_no_temporary(tmp_path):
    """A crash mid-write must not commit the half-written temporary: the old bytes stay, nothing else is left."""
    p = tmp_path / "metrics.json"
    p.write_text('{"old": 1}')
    with pytest.raises(RuntimeError, match="crash mid-write"):
        with atomic_path(p) as tmp:
            tmp.write_text('{"new": ')
            raise RuntimeError("crash mid-write")
    assert p.read_text() == '{"old": 1}' and [q.name for q in tmp_path.iterdir()] == ["metrics.json"]

    def half(tmp):
        with open(tmp, "wb") as f:
            f.write(b"\x93NUMPY half")
        raise KeyboardInterrupt           # any BaseException: interrupted, not only failed
    d = tmp_path / "d.npy"
    np.save(d, np.arange(3))
    old = d.read_bytes()
    with pytest.raises(KeyboardInterrupt):
        atomic_write_with(d, half)
    assert d.read_bytes() == old and sorted(q.name for q in tmp_path.iterdir()) == ["d.npy", "metrics.json"]
    new = tmp_path / "new.txt"            # no old file: none is created
    with pytest.raises(RuntimeError):
        with atomic_path(new) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert not new.exists() and sorted(q.name for q in tmp_path.iterdir()) == ["d.npy", "metrics.json"]


def test_json_is_strict_non_finite_floats_become_null(tmp_path):
    """A diverging run's metrics.json had ``"train/loss": NaN``: not JSON; strict readers refuse it."""
    import json

    from src.utils.io import atomic_write_json

    p = tmp_path / "metrics.json"
    atomic_write_json(p, {"train/loss": float("nan"), "val/R@1": np.float32(12.5), "lr": float("inf"),
                          "nested": [{"p75": np.float64("nan")}, (-float("inf"), np.int64(3))],
                          "arr": np.array([1.0, np.nan, np.inf]), "scalar0d": np.array(np.nan),
                          "ok": np.bool_(True), "path": tmp_path})

    def refuse(token):
        raise AssertionError(f"non-strict JSON token {token}")

    d = json.loads(p.read_text(), parse_constant=refuse)
    assert d == {"train/loss": None, "val/R@1": 12.5, "lr": None, "nested": [{"p75": None}, [None, 3]],
                 "arr": [1.0, None, None], "scalar0d": None, "ok": True, "path": str(tmp_path)}


def test_json_allow_nan_keeps_the_tokens_for_a_file_that_must_round_trip_nan(tmp_path):
    import json
    import math

    from src.utils.io import atomic_write_json

    atomic_write_json(tmp_path / "c.json", {"std": float("nan"), "a": [np.float64("inf")]}, allow_nan=True)
    d = json.loads((tmp_path / "c.json").read_text())
    assert math.isnan(d["std"]) and d["a"] == [math.inf]
