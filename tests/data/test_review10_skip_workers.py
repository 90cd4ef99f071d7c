"""Review images-10, bug 2: images skipped (``on_error=skip``) inside DataLoader worker processes
(``num_workers > 0``) were recorded only in the worker's copy of the skip record, so the process that
iterates the loader -- ``src.evaluate``'s ``skipped_images`` and ``[warn]`` line, training's metrics.json
for the mining cache, BatchNorm recalibration and k-means init -- saw none of them. The workers now
record their skips for the process that built the dataset, whatever the start method."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import ConcatDataset, DataLoader, Subset

from src.data.images import (ImageListDataset, collate_skip_none, make_transform, reset_skipped, skipped_images,
                             skipped_report)

from ._vpr_files import write_image


@pytest.fixture
def paths(tmp_path):
    good = [str(write_image(tmp_path / f"g{i}.jpg", i)) for i in range(4)]
    bad = tmp_path / "cut.jpg"
    bad.write_bytes(b"\xff\xd8\xff\xe0 not a jpeg")
    reset_skipped()
    yield [good[0], str(bad), good[1], str(tmp_path / "missing.png"), good[2], good[3]]
    reset_skipped()


def _indices(loader) -> list[int]:
    return sorted(int(i) for b in loader if b is not None for i in b[1])


@pytest.mark.parametrize("workers", [0, 2])
def test_skips_in_worker_processes_reach_the_reading_process(paths, workers):
    ds = ImageListDataset(paths, make_transform((8, 8)), on_error="skip")
    loader = DataLoader(ds, batch_size=2, num_workers=workers, collate_fn=collate_skip_none)
    assert _indices(loader) == [0, 2, 4, 5]
    got = skipped_images()
    assert sorted(got) == sorted([paths[1], paths[3]])
    assert "not found" in got[paths[3]] and "corrupt or unreadable" in got[paths[1]]
    assert skipped_report() == {"count": 2, "files": sorted([paths[1], paths[3]])}
    # a second pass over the same files counts each image once
    assert _indices(loader) == [0, 2, 4, 5] and skipped_report()["count"] == 2
    reset_skipped()
    assert skipped_images() == {} and skipped_report() == {"count": 0, "files": []}


def test_wrapped_dataset_in_workers(paths):
    ds = ImageListDataset(paths, make_transform((8, 8)), on_error="skip")
    wrapped = ConcatDataset([Subset(ds, [0, 1, 2]), Subset(ds, [3, 4])])
    # the record travels as an attribute of the dataset: spawned workers get it too (checked by hand; a
    # spawned worker re-imports torch, too slow for this suite)
    loader = DataLoader(wrapped, batch_size=2, num_workers=1, collate_fn=collate_skip_none)
    assert _indices(loader) == [0, 2, 4]
    assert sorted(skipped_images()) == sorted([paths[1], paths[3]])


def test_extract_descriptors_with_workers_reports_the_skips(paths):
    from src.retrieval.evaluation import extract_descriptors

    model = lambda x: x.mean((2, 3))  # noqa: E731 - (B, 3, H, W) -> (B, 3)
    desc, valid = extract_descriptors(model, paths, make_transform((8, 8)), batch_size=2, num_workers=1,
                                      on_error="skip", progress=False, return_valid=True)
    assert valid.tolist() == [True, False, True, False, True, True]
    assert np.isnan(desc[~valid]).all() and np.isfinite(desc[valid]).all()
    assert skipped_report()["files"] == sorted([paths[1], paths[3]])


def test_raise_mode_still_raises_in_workers(paths):
    ds = ImageListDataset(paths, make_transform((8, 8)), on_error="raise")
    with pytest.raises(Exception, match="cut.jpg"):
        list(DataLoader(ds, batch_size=2, num_workers=1, collate_fn=collate_skip_none))
    assert skipped_images() == {}
    assert isinstance(ds[0][0], torch.Tensor)
