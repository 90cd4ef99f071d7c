"""Review images-10, bug 2: ``src.evaluate on_error=skip num_workers=1`` wrote ``skipped_images: {count: 0}``
and printed no ``[warn] ... skipped`` line, though a query was left out of Recall@N: the image was skipped
in a DataLoader worker process. The dataset and the scoring are stubbed; the checkpoint, the image reading
in worker processes (extract_descriptors) and the JSON writing are real."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from src.training import eval_job
from tests.conftest import compose_cfg
from tests.data._vpr_files import write_image
from tests.models.test_hubconf import TINY_MSGC, _write_ckpt


@pytest.mark.parametrize("workers", [0, 1])
def test_worker_skips_are_in_the_json_and_on_the_console(tmp_path, monkeypatch, capsys, workers):
    import src.retrieval.evaluation as evaluation

    q = [str(write_image(tmp_path / "q" / f"{i}.jpg", i)) for i in range(3)]
    cut = tmp_path / "q" / "cut.jpg"
    cut.write_bytes(b"\xff\xd8\xff\xe0 half a jpeg")
    q.insert(1, str(cut))
    source = SimpleNamespace(name="fake_test", num_queries=len(q), num_db=10, pos_dist_thr=25.0, q_paths=q)

    def fake_evaluate_source(model, source, num_workers=0, on_error="raise", **kw):
        _, ok = evaluation.extract_descriptors(lambda x: x.mean((2, 3)), source.q_paths,
                                               evaluation.make_transform((8, 8)), batch_size=2,
                                               num_workers=num_workers, on_error=on_error, progress=False,
                                               return_valid=True)
        return {"name": source.name, "recall": {"R@1": 100.0}, "num_queries": int(ok.sum()), "num_db": 10,
                "num_queries_with_positives": int(ok.sum()), "timing": {},
                "skipped": {"db": 0, "queries": int((~ok).sum())}}

    monkeypatch.setattr(eval_job, "prepare_dataset", lambda data, timings: None)
    monkeypatch.setattr(eval_job, "place_sources", lambda data, splits: {s: source for s in splits})
    monkeypatch.setattr(evaluation, "count_with_positives", lambda source, *a, **k: 3)
    monkeypatch.setattr(evaluation, "evaluate_source", fake_evaluate_source)
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    cfg = compose_cfg("eval", [f"ckpt_path={tmp_path / 'm.ckpt'}", f"output={tmp_path / 'res.json'}",
                               "log_tensorboard=false", "device=cpu", "on_error=skip", f"num_workers={workers}"],
                      tmp_path / "run")
    eval_job.evaluate(cfg)
    saved = json.loads((tmp_path / "res.json").read_text())
    assert saved["skipped"] == {"db": 0, "queries": 1}
    assert saved["skipped_images"] == {"count": 1, "files": [str(cut)]}
    assert f"[warn] 1 unreadable image(s) skipped (on_error=skip), e.g. {cut}" in capsys.readouterr().err
    assert np.isclose(saved["recall"]["R@1"], 100.0)
