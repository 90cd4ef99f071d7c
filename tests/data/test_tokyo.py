"""Tokyo 24/7 dataset facts: query conditions and panorama ids."""
from __future__ import annotations

import numpy as np
import pytest

from src.data import tokyo


def test_conditions_and_panorama_parsing():
    names = ["247query_v3/00010.jpg", "247query_v3/00011.jpg", "247query_v3/00012.jpg", "x/00730.jpg"]
    assert tokyo.query_conditions(names) == ["day", "sunset", "night", "day"]
    assert tokyo.query_conditions(["a.jpg", "b.jpg", "c.jpg"]) == ["day", "sunset", "night"]  # position
    db = ["03814/381418.231_3946450.428/JHVdmPpMNQcjBfR7qsWEtA_012_000.jpg",
          "03814/381418.231_3946450.428/JHVdmPpMNQcjBfR7qsWEtA_012_330.png",
          "03814/381418.302_3946224.781/2XZoVaRk01qixrztwJWsEA_012_000.jpg"]
    assert tokyo.panorama_key(db[0]) == "JHVdmPpMNQcjBfR7qsWEtA"
    assert tokyo.panorama_ids(db).tolist() == [0, 0, 1]
    # names without a panorama id: grouped by identical position
    pos = np.array([[5.0, 5.0], [1.0, 1.0], [5.0, 5.0]])
    assert tokyo.panorama_ids(["a.jpg", "b.jpg", "c.jpg"], pos).tolist() == [0, 1, 0]
    with pytest.raises(ValueError):
        tokyo.panorama_ids(["a.jpg"])
