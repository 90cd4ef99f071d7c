"""Tokyo 24/7 retrieval protocol: panorama NMS on a hand-built case, query resizing."""
from __future__ import annotations

import numpy as np
import pytest

from src.retrieval import tokyo


def test_panorama_nms_keeps_best_cutout_and_refills():
    pano = np.repeat([0, 1, 2, 3], 3)            # 4 panoramas x 3 cutouts: db 0-2 pano 0, 3-5 pano 1 ...
    pred = np.array([[4, 3, 5, 0, 7, 1, 11, 9],  # panos 1,1,1,0,2,0,3,3 -> keep 4, 0, 7, 11
                     [2, 1, 0, -1, -1, -1, -1, -1]])
    dist = np.arange(16, dtype=np.float32).reshape(2, 8)
    out, d = tokyo.panorama_nms(pred, pano, 3, dist=dist)
    np.testing.assert_array_equal(out, [[4, 0, 7], [2, -1, -1]])
    np.testing.assert_array_equal(d[0], [0, 3, 4])
    assert d[1, 0] == 8 and np.isinf(d[1, 1:]).all()
    np.testing.assert_array_equal(tokyo.panorama_nms(pred, pano, 4)[0], [4, 0, 7, 11])
    assert tokyo.search_depth(25, pano) == 300 and tokyo.search_depth(25, None) == 25


def test_query_transform_policies():
    q = np.zeros((2448, 3264, 3), np.uint8)  # iPhone query size
    assert tokyo.query_transform(640, None)(q).shape == (3, 480, 640)
    assert tokyo.query_transform("model", (120, 160))(q).shape == (3, 120, 160)
    assert tokyo.query_transform((60, 80), (120, 160))(q).shape == (3, 60, 80)
    assert tokyo.query_transform(None, None)(q[:10, :12]).shape == (3, 10, 12)
    with pytest.raises(ValueError):
        tokyo.query_transform("huge", None)
