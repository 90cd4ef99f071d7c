"""Review (paths): where prepare() writes the synthetic city.

* ``data.root='~/city'``: prepare() rendered a new city into a folder literally named ``~`` (no expanduser) while
  the split loaders read ``$HOME/city``.
* ``root=<a symlink to a city>`` with ``force``: the link itself was renamed aside and replaced by a real folder
  (its target kept the old city; a ``.<link>.old-*`` link was left behind forever).
* ``root=.`` in an empty folder: refused as "not empty" because of the run's own lock file ``..lock`` inside it."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from src.data.synthetic import dataset as ds
from src.data.synthetic import make_config, prepare, read_manifest
from src.data.synthetic.naming import expand_data_root

from .test_review9_city_guard import _city
from .test_synthetic_prepare import SMALLER

NEW_HASH = ds.config_hash(make_config("tiny", 0, dict(SMALLER)))


@pytest.fixture
def no_generation(monkeypatch):
    """generate() stands in for the renderer: a city's entries and this config's manifest (no images)."""
    calls = []

    def fake_generate(cfg, out, **kw):
        calls.append(Path(out))
        _city(Path(out), stale=False)

    monkeypatch.setattr(ds, "generate", fake_generate)
    return calls


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_a_root_that_is_a_link_regenerates_its_target_and_keeps_the_link(tmp_path, no_generation):
    target = _city(tmp_path / "city_copy")                          # an older generator's city
    link = tmp_path / "city_link"
    link.symlink_to("city_copy")
    stray = tmp_path / f".city_link.old-{_dead_pid()}-0123abcd"     # what an older version left behind
    stray.symlink_to("city_copy")
    assert prepare(link, preset="tiny", seed=0, overrides=SMALLER, progress=False, force=True) == link
    assert link.is_symlink() and os.readlink(link) == "city_copy"   # the link stays a link ...
    assert read_manifest(target)["hash"] == NEW_HASH                # ... and its target holds the new city
    assert no_generation[0].parent == tmp_path and no_generation[0].name.startswith(".city_copy.tmp-")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".city_copy.lock", "city_copy", "city_link"]


def test_a_link_to_an_empty_folder_gets_the_city_in_that_folder(tmp_path, no_generation):
    disk = tmp_path / "big disk"
    (disk / "city").mkdir(parents=True)
    link = tmp_path / "data" / "city"
    link.parent.mkdir()
    link.symlink_to(disk / "city")
    prepare(link, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert link.is_symlink() and read_manifest(disk / "city")["hash"] == NEW_HASH
    assert sorted(p.name for p in link.parent.iterdir()) == ["city"]   # nothing beside the link


def test_root_dot_in_an_empty_folder_generates_there(tmp_path, monkeypatch, no_generation):
    here = tmp_path / "syn_dot"
    here.mkdir()
    monkeypatch.chdir(here)
    assert prepare(".", preset="tiny", seed=0, overrides=SMALLER, progress=False) == Path(".")
    assert read_manifest(".")["hash"] == NEW_HASH                   # "." is still the (new) city folder
    assert os.path.samefile(os.getcwd(), here)
    assert sorted(p.name for p in here.iterdir()) == sorted(ds.CITY_ENTRIES)   # no lock file inside
    assert sorted(p.name for p in tmp_path.iterdir()) == [".syn_dot.lock", "syn_dot"]
    assert prepare(".", preset="tiny", seed=0, overrides=SMALLER, progress=False) == Path(".")
    assert len(no_generation) == 1                                  # then reused as any root


def test_a_tilde_root_is_the_home_folder(tmp_path, monkeypatch, no_generation):
    home, launch = tmp_path / "home", tmp_path / "launch"
    launch.mkdir()
    _city(home / "city", stale=False)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(launch)
    assert prepare("~/city", preset="tiny", seed=0, overrides=SMALLER, progress=False) == home / "city"
    assert not no_generation                                        # the city there is reused, nothing rendered
    assert prepare("~/new", preset="tiny", seed=0, overrides=SMALLER, progress=False) == home / "new"
    assert read_manifest(home / "new")["hash"] == NEW_HASH
    assert list(launch.iterdir()) == []                              # no folder literally named "~"


def test_data_root_is_expanded_once_for_every_reader(tmp_path, monkeypatch):
    """The composed data node: prepare, the split loaders (``${...root}``) and the run's record read one folder."""
    monkeypatch.setenv("HOME", str(tmp_path))
    data = OmegaConf.create({"root": "~/city", "prepare": {"root": "${..root}"},
                             "splits": {"test": {"mat_path": "${...root}/datasets/synthetic_test.mat"}}})
    assert expand_data_root(data) == f"{tmp_path}/city"
    assert data.prepare.root == f"{tmp_path}/city"
    assert data.splits.test.mat_path == f"{tmp_path}/city/datasets/synthetic_test.mat"
    assert expand_data_root({"root": "~/x"}) == f"{tmp_path}/x" and expand_data_root({}) is None


def test_localize_ensure_city_expands_data_root(tmp_path, monkeypatch, no_generation):
    from src.localization.cli import ensure_city

    _city(tmp_path / "city", stale=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    data = OmegaConf.create({"root": "~/city", "preset": "tiny", "seed": 0, "overrides": dict(SMALLER)})
    assert ensure_city(data) == tmp_path / "city" and not no_generation
    assert data.root == str(tmp_path / "city")                       # later reads (fix_std, measured) agree


def test_a_mount_point_root_is_refused_before_any_work(tmp_path, monkeypatch, no_generation):
    from src.utils.errors import DataError

    root = tmp_path / "mnt"
    root.mkdir()
    monkeypatch.setattr(os.path, "ismount", lambda p: Path(p) == root)
    with pytest.raises(DataError, match=r"mnt: root is a mount point .*use a folder inside it$"):
        prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert not no_generation


def test_a_root_link_loop_is_one_line(tmp_path, no_generation):
    from src.utils.errors import DataError

    (tmp_path / "a").symlink_to("b")
    (tmp_path / "b").symlink_to("a")
    with pytest.raises(DataError, match=r"a: symlink loop$"):
        prepare(tmp_path / "a", preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert not no_generation
