"""Evaluation end to end: extraction, search, Recall@N by condition, NMS, skipping, reports."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from src.data.sources import PlaceSource
from src.retrieval.evaluation import (evaluate_descriptors, evaluate_source, extract_descriptors, fit_pca_whitening,
                                      recall_table_markdown, save_results_json)
from src.utils.errors import DataError


def test_extract_descriptors_batched_and_restores_mode(colour_source, mean_colour_model):
    mean_colour_model.train()
    d = extract_descriptors(mean_colour_model, colour_source.db_paths, batch_size=5, progress=False)
    assert d.shape == (12, 3) and d.dtype == np.float32 and mean_colour_model.training
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-5)
    # the 3 images of one place (same colour, small noise) have nearly equal descriptors
    assert np.abs(d[0] - d[1]).max() < 0.01 and np.abs(d[0] - d[3]).max() > 0.1
    # native sizes (no resize) also work: images of different sizes are forwarded one by one
    mixed = extract_descriptors(mean_colour_model, colour_source.db_paths[:2] + colour_source.q_paths[:2],
                                batch_size=4, progress=False)
    assert mixed.shape == (4, 3) and np.isfinite(mixed).all()


def test_evaluate_source_recall_and_conditions(colour_source, mean_colour_model):
    res = evaluate_source(mean_colour_model, colour_source, image_size=(8, 8), batch_size=4, ns=(1, 3, 5),
                          progress=False)
    # 8 queries; query 7 matches place 3's colour but stands 60 m away -> never correct
    assert res["recall"] == {"R@1": 87.5, "R@3": 87.5, "R@5": 87.5}
    assert res["recall_by_condition"] == {"day": {"R@1": 100.0, "R@3": 100.0, "R@5": 100.0},
                                          "night": {"R@1": 75.0, "R@3": 75.0, "R@5": 75.0}}
    assert res["num_queries"] == 8 and res["num_db"] == 12 and res["num_queries_with_positives"] == 7
    assert res["predictions"].shape == (8, 5) and res["correct"].shape == (8, 5)
    # top-3 of query 2 (place 1) are the three place-1 images
    assert sorted(res["predictions"][2, :3].tolist()) == [3, 4, 5]
    assert set(res["timing"]) == {"extract_db_s", "extract_q_s", "search_s"} and "distances" not in res
    # queries resized differently from the database (list as Hydra passes it; long side as for Tokyo)
    for qr in ([6, 6], 10, "model"):
        r = evaluate_source(mean_colour_model, colour_source, image_size=(8, 8), ns=(1,), query_resize=qr,
                            progress=False)
        assert r["recall"]["R@1"] == 87.5 and r["query_resize"] == qr


def test_evaluate_descriptors_with_panorama_nms():
    # 2 panoramas x 3 cutouts at one place, 1 far panorama; queries near the first place
    utm_db = np.array([[0, 0]] * 6 + [[500, 0]] * 3, dtype=float)
    db_desc = np.eye(9, dtype=np.float32)
    q_desc = np.zeros((1, 9), np.float32)
    q_desc[0, [6, 7, 0, 3]] = [1.0, 0.9, 0.8, 0.7]  # nearest: far pano cutouts first, then 0, 3
    src = PlaceSource("pano", [f"{i}.png" for i in range(9)], ["q.jpg"], utm_db, np.array([[3.0, 0.0]]),
                      db_panorama=np.repeat([0, 1, 2], 3))
    res = evaluate_descriptors(q_desc, db_desc, src, ns=(1, 2, 3), return_distances=True)
    assert res["nms"] and res["predictions"][0].tolist() == [6, 0, 3]  # one cutout per panorama
    q_sq = 1.0 + 0.81 + 0.64 + 0.49  # ||q - e_j||^2 = ||q||^2 + 1 - 2 q_j
    np.testing.assert_allclose(res["distances"][0], q_sq + 1 - 2 * np.array([1.0, 0.8, 0.7]), rtol=1e-5)
    assert res["recall"] == {"R@1": 0.0, "R@2": 100.0, "R@3": 100.0}
    plain = evaluate_descriptors(q_desc, db_desc, src, ns=(1, 2, 3), use_nms=False)
    assert plain["predictions"][0].tolist() == [6, 7, 0] and plain["recall"]["R@2"] == 0.0
    for backend in ("numpy", "faiss", "hnsw", "ivf"):  # same answer on 9 points (ivf: 1 list)
        r = evaluate_descriptors(q_desc, db_desc, src, ns=(1, 2, 3), backend=backend)
        assert r["predictions"][0].tolist() == [6, 0, 3], backend
    with pytest.raises(ValueError):
        evaluate_descriptors(q_desc, db_desc[:3], src)


def test_skip_corrupt_images_in_evaluation(colour_source, mean_colour_model):
    with open(colour_source.db_paths[4], "wb") as fh:   # a place-1 database image
        fh.write(b"garbage")
    with open(colour_source.q_paths[0], "wb") as fh:
        fh.write(b"garbage")
    with pytest.raises(DataError, match="1_1.png"):
        evaluate_source(mean_colour_model, colour_source, image_size=(8, 8), progress=False)
    res = evaluate_source(mean_colour_model, colour_source, image_size=(8, 8), ns=(1, 2), on_error="skip",
                          progress=False)
    assert res["skipped"] == {"db": 1, "queries": 1} and res["num_db"] == 11 and res["num_queries"] == 7
    assert 4 not in res["predictions"].ravel() and (res["predictions"][0] == -1).all()
    assert res["recall"]["R@1"] == pytest.approx(100.0 * 6 / 7)


def test_pca_options(colour_source, mean_colour_model):
    res = evaluate_source(mean_colour_model, colour_source, image_size=(8, 8), ns=(1,), progress=False,
                          pca_fit_source=colour_source, pca_dim=2)
    assert "pca_fit_s" in res["timing"] and res["recall"]["R@1"] == 87.5
    x = np.random.default_rng(0).standard_normal((200, 6)).astype(np.float32) * [5, 1, 1, 1, 1, 0.1]
    tf = fit_pca_whitening(x, dim=3)
    y = tf(torch.from_numpy(x.astype(np.float32))).numpy()
    assert y.shape == (200, 3)
    np.testing.assert_allclose(np.linalg.norm(y, axis=1), 1.0, rtol=1e-5)
    # a callable and an nn.Module are both accepted as `pca`
    for pca in (lambda z: z[:, :2], torch.nn.Identity()):
        r = evaluate_source(mean_colour_model, colour_source, image_size=(8, 8), ns=(1,), pca=pca, progress=False)
        assert r["recall"]["R@1"] >= 75.0


def test_markdown_table_and_json(tmp_path):
    a = {"recall": {"R@1": 50.0, "R@5": 75.25}, "recall_by_condition": None, "predictions": np.zeros((2, 5))}
    b = {"recall": {"R@1": 60.0, "R@5": float("nan")},
         "recall_by_condition": {"night": {"R@1": 10.0, "R@5": 20.0}, "day": {"R@1": 90.0, "R@5": 95.0}}}
    md = recall_table_markdown({"NetVLAD": a, "MSGC": b}, condition_ns=(1, 5))
    lines = md.strip().splitlines()
    assert lines[0] == "| Model | R@1 | R@5 |"
    assert lines[2] == "| NetVLAD | 50.0 | 75.2 |" and lines[3] == "| MSGC | 60.0 | – |"
    assert lines[5] == "| Model | Day R@1 | Day R@5 | Night R@1 | Night R@5 |"
    assert lines[7] == "| NetVLAD | – | – | – | – |" and lines[8] == "| MSGC | 90.0 | 95.0 | 10.0 | 20.0 |"
    out = tmp_path / "res" / "results.json"
    save_results_json(out, {"NetVLAD": a, "MSGC": b})
    data = json.loads(out.read_text())
    assert "predictions" not in data["NetVLAD"] and data["MSGC"]["recall"]["R@5"] is None
    save_results_json(out, {"NetVLAD": a}, include_arrays=True)
    assert json.loads(out.read_text())["NetVLAD"]["predictions"] == [[0.0] * 5] * 2
    assert [p.name for p in out.parent.iterdir()] == ["results.json"]  # no temp files left
