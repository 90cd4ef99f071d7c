"""Top-k grid colours and the Recall@N curve figure."""
from __future__ import annotations

import numpy as np
import torch

from src.retrieval.visualize import GREEN, RED, recall_curve_figure, topk_grid


def test_topk_grid_borders(colour_source):
    pred = np.array([[0, 3, -1], [4, 5, 6]])
    correct = np.array([[True, False, False], [True, True, False]])
    g = topk_grid(colour_source.q_paths[:2], colour_source.db_paths, pred, correct, k=3, thumb=(10, 12),
                  border=2, gap=1)
    assert isinstance(g, torch.Tensor) and g.dtype == torch.uint8 and g.shape[0] == 3
    cell_h, cell_w = 14, 16
    assert g.shape[1:] == (2 * cell_h + 1, cell_w + 3 + 3 * cell_w + 2)
    img = g.permute(1, 2, 0).numpy()
    x0 = cell_w + 3
    assert tuple(img[0, x0]) == GREEN                 # row 0, rank 1 correct
    assert tuple(img[0, x0 + cell_w + 1]) == RED      # row 0, rank 2 wrong
    assert tuple(img[cell_h + 1, x0 + 2 * (cell_w + 1)]) == RED
    # the thumbnail content is the image (place 0 is red in RGB)
    inner = img[5, x0 + 6]
    assert inner[0] > 200 and inner[1] < 40 and inner[2] < 40


def test_recall_curve_figure():
    fig = recall_curve_figure({"R@1": 40.0, "R@5": 60.0, "R@10": 70.0})
    line = fig.axes[0].lines[0]
    assert list(line.get_xdata()) == [1, 5, 10] and list(line.get_ydata()) == [40.0, 60.0, 70.0]
    fig2 = recall_curve_figure({"a": {"R@1": 1.0}, "b": {"R@1": 2.0, "R@5": 3.0}})
    assert len(fig2.axes[0].lines) == 2
