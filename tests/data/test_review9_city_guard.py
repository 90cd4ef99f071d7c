"""Review 9: prepare() replaced (renamed aside, then removed) any non-empty folder holding *some* manifest.json.

Only a folder holding this generator's manifest (its ``hash`` and ``config``) and nothing but a city's own
entries may be replaced; anything else is the one-line "not empty ... refusing to overwrite" DataError."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from src.data.synthetic import dataset as ds
from src.data.synthetic import make_config, prepare, read_manifest
from src.utils.errors import DataError

from .test_synthetic_prepare import SMALLER


def _tree(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None) for p in sorted(root.rglob("*"))}


def _city(root: Path, stale: bool = True) -> Path:
    """The entries of a generated city, with a manifest of this generator (an older one's hash if ``stale``)."""
    cfg = make_config("tiny", 0, dict(SMALLER))
    for s in ds.SPLITS:
        (root / "datasets").mkdir(parents=True, exist_ok=True)
        (root / "datasets" / f"synthetic_{s}.mat").write_bytes(b"old")
    (root / "places365").mkdir()
    (root / "places365" / "categories_places365.txt").write_text("")
    for d in ("database", "queries_real", "meta"):
        (root / d).mkdir()
    (root / "manifest.json").write_text(json.dumps({"generator": "src.data.synthetic", "config": cfg,
                                                    "hash": "0" * 64 if stale else ds.config_hash(cfg)}))
    return root


@pytest.fixture
def no_generation(monkeypatch):
    """generate() stands in for the renderer: a new manifest in the temporary folder (no images)."""
    calls = []

    def fake_generate(cfg, out, **kw):
        calls.append(out)
        Path(out).mkdir(parents=True)
        (Path(out) / "manifest.json").write_text(json.dumps({"hash": ds.config_hash(cfg), "config": dict(cfg)}))

    monkeypatch.setattr(ds, "generate", fake_generate)
    return calls


@pytest.mark.parametrize("manifest", [
    {"name": "my-web-app", "version": "1.0"},                       # some other tool's manifest
    {"hash": "abc", "config": "not a mapping"},
    ["a", "list"],
    "just a string",
])
def test_a_folder_with_some_other_manifest_is_left_alone(tmp_path, manifest, no_generation):
    root = tmp_path / "my_project"
    (root / "src").mkdir(parents=True)
    (root / "src" / "thesis_notes.txt").write_text("months of work\n")
    (root / "manifest.json").write_text(json.dumps(manifest))
    before = _tree(root)
    with pytest.raises(DataError, match=r"my_project: folder is not empty and holds no synthetic-city manifest\.json; "
                                        r"refusing to overwrite it \(choose another root\)$") as ei:
        prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert "\n" not in str(ei.value)
    assert _tree(root) == before and not no_generation
    assert sorted(p.name for p in tmp_path.iterdir()) == [".my_project.lock", "my_project"]   # no aside copy


def test_a_complete_looking_folder_with_a_foreign_manifest_is_refused_not_crashed(tmp_path, no_generation):
    """A folder with a city's files but a list as manifest.json: was an AttributeError on the reuse check."""
    root = _city(tmp_path / "syn")
    (root / "manifest.json").write_text("[1, 2]")
    with pytest.raises(DataError, match="holds no synthetic-city manifest.json; refusing to overwrite"):
        prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert (root / "manifest.json").read_text() == "[1, 2]" and not no_generation


@pytest.mark.parametrize("force", [False, True])
def test_a_city_manifest_beside_the_users_own_files_is_refused(tmp_path, force, no_generation):
    """A real city manifest is not enough: a folder that also holds something a city does not is not replaced."""
    root = _city(tmp_path / "syn")
    (root / "notes.txt").write_text("mine")
    before = _tree(root)
    with pytest.raises(DataError, match=r"syn: folder is not empty and holds 'notes\.txt', which is no part of a "
                                        r"synthetic city; refusing to overwrite it \(choose another root\)$"):
        prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False, force=force)
    assert _tree(root) == before and not no_generation


def test_the_cli_refuses_such_a_folder_too(tmp_path, capsys, no_generation):
    from tests.reliability._cli import run_cli

    root = tmp_path / "app"
    (root / "src").mkdir(parents=True)
    (root / "manifest.json").write_text('{"name": "app"}')
    code, err = run_cli("src.data.synthetic", [f"root={root}", "preset=tiny", "progress=false"], tmp_path, capsys)
    assert code == 2 and "refusing to overwrite it" in err, err
    assert sorted(p.name for p in root.iterdir()) == ["manifest.json", "src"] and not no_generation


def test_an_old_city_is_still_replaced(tmp_path, no_generation):
    """An older generator's city, with the temporary file of an interrupted manifest write, is replaced."""
    root = _city(tmp_path / "syn")
    (root / ".tmp-abcd1234.json").write_text("{\"hash\": ")               # a killed atomic_write_json
    assert prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False) == root
    assert len(no_generation) == 1
    assert read_manifest(root)["hash"] == ds.config_hash(make_config("tiny", 0, dict(SMALLER)))
    assert sorted(p.name for p in root.iterdir()) == ["manifest.json"]      # the fake generator's whole output
    assert sorted(p.name for p in tmp_path.iterdir()) == [".syn.lock", "syn"]


@pytest.mark.slow
def test_a_real_generated_city_is_replaced_with_force(tmp_path):
    """Two real generations (~15 s on one busy core); the fast path is test_an_old_city_is_still_replaced."""
    root = tmp_path / "syn"
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    prepare(root, preset="tiny", seed=0, overrides={**SMALLER, "queries_test": 3}, progress=False, force=True)
    assert read_manifest(root)["config"]["queries_test"] == 3
    assert sorted(p.name for p in root.iterdir()) == sorted(ds.CITY_ENTRIES)
