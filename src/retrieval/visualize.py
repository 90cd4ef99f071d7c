"""Qualitative retrieval figures: a top-k image grid (TensorBoard ``add_image``) and a Recall@N curve."""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import torch

GREEN = (40, 200, 40)
RED = (220, 30, 30)
GREY = (128, 128, 128)
WHITE = (255, 255, 255)


def _thumb(path: str | None, thumb: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 thumbnail; a grey tile when the image is missing or unreadable.

    Decoded as the descriptors are (:func:`src.data.images.load_image`: upright, RGB), so a grid never
    shows an image the retrieval read as unreadable, or the other way round."""
    import cv2

    from src.data.images import load_image
    from src.utils.errors import DataError

    h, w = thumb
    if path is not None:
        try:
            img = np.asarray(load_image(path))
        except DataError:
            img = None
        if img is not None and img.size:
            return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    tile = np.full((h, w, 3), 64, np.uint8)
    cv2.line(tile, (0, 0), (w - 1, h - 1), GREY, 1)
    cv2.line(tile, (0, h - 1), (w - 1, 0), GREY, 1)
    return tile


def _framed(img: np.ndarray, color: tuple[int, int, int], border: int) -> np.ndarray:
    out = np.empty((img.shape[0] + 2 * border, img.shape[1] + 2 * border, 3), np.uint8)
    out[:] = color
    out[border:border + img.shape[0], border:border + img.shape[1]] = img
    return out


def topk_grid(query_paths: Sequence[str], db_paths: Sequence[str], pred_idx: np.ndarray, correct: np.ndarray,
              k: int = 5, thumb: tuple[int, int] = (96, 128), border: int = 4, gap: int = 4,
              max_queries: int = 16) -> torch.Tensor:
    """Grid with one row per query: the query (white frame) then its top-``k`` retrievals framed
    green (true positive) or red (wrong); ``-1`` predictions show an empty grey tile.

    Returns
    -------
    uint8 tensor (3, H, W) — pass directly to ``SummaryWriter.add_image`` (CHW).
    """
    pred = np.asarray(pred_idx)
    corr = np.asarray(correct, dtype=bool)
    nq = min(len(query_paths), len(pred), max_queries)
    k = int(min(k, pred.shape[1] if pred.ndim == 2 else 0))
    th, tw = int(thumb[0]), int(thumb[1])
    cell_h, cell_w = th + 2 * border, tw + 2 * border
    big_gap = 3 * gap  # separates the query column from the retrievals
    H = max(1, nq * cell_h + max(0, nq - 1) * gap)
    W = cell_w + big_gap + k * cell_w + max(0, k - 1) * gap
    canvas = np.full((H, W, 3), 255, np.uint8)
    for r in range(nq):
        y = r * (cell_h + gap)
        canvas[y:y + cell_h, :cell_w] = _framed(_thumb(query_paths[r], (th, tw)), (200, 200, 200), border)
        for j in range(k):
            x = cell_w + big_gap + j * (cell_w + gap)
            i = int(pred[r, j])
            path = db_paths[i] if 0 <= i < len(db_paths) else None
            color = GREY if path is None else (GREEN if corr[r, j] else RED)
            canvas[y:y + cell_h, x:x + cell_w] = _framed(_thumb(path, (th, tw)), color, border)
    return torch.from_numpy(np.ascontiguousarray(canvas.transpose(2, 0, 1)))


def recall_curve_figure(recall: Mapping[str, float] | Mapping[str, Mapping[str, float]],
                        title: str | None = "Recall@N"):
    """Matplotlib Figure of Recall@N against N.

    ``recall`` is one ``{"R@1": ..., "R@5": ...}`` dict or ``{label: such dict}`` for several curves.
    """
    from matplotlib.figure import Figure  # no pyplot: no global state, works headless

    curves = {"": recall} if recall and all(not isinstance(v, Mapping) for v in recall.values()) else dict(recall)
    fig = Figure(figsize=(5, 3.6), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    for label, rec in curves.items():
        pts = sorted((int(str(k).split("@")[1]), float(v)) for k, v in rec.items())
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o", label=label or None)
    ax.set_xlabel("N (number of top retrievals)")
    ax.set_ylabel("Recall@N (%)")
    ax.set_ylim(0, 100)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if any(curves):
        ax.legend(loc="lower right")
    fig.tight_layout()
    return fig
