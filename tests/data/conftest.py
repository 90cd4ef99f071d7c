"""Fixtures writing tiny datasets in exactly the real on-disk formats."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.data.dbstruct import DbStruct, save_dbstruct

from ._vpr_files import write_image


@pytest.fixture
def pitts_root(tmp_path: Path):
    """Pitts30k layout: root/datasets/pitts30k_test.mat, root/000/..., root/queries_real/000/..."""
    root = tmp_path / "Pittsburgh"
    db_names = [f"000/{p:06d}_pitch{pi}_yaw{y}.jpg" for p in (0, 12) for pi in (1, 2) for y in (1, 2)]
    q_names = [f"000/{p:06d}_pitch1_yaw{y}.jpg" for p in (5, 7) for y in (1, 3)]
    utm_db = np.repeat([[585000.0, 4477000.0], [585100.0, 4477050.0]], 4, axis=0)
    utm_q = np.repeat([[585003.0, 4477004.0], [585090.0, 4477045.0]], 2, axis=0)
    db = DbStruct("test", db_names, utm_db, q_names, utm_q, 25.0, 625.0, 100.0)
    save_dbstruct(db, root / "datasets" / "pitts30k_test.mat")
    for i, n in enumerate(db_names):
        write_image(root / n, i)
    for i, n in enumerate(q_names):
        write_image(root / "queries_real" / n, 100 + i)
    return root, db


PANOS = ["JHVdmPpMNQcjBfR7qsWEtA", "2XZoVaRk01qixrztwJWsEA", "EcV18sLmtizZ6g87b26hvQ"]


@pytest.fixture
def tokyo_root(tmp_path: Path):
    """Tokyo 24/7 layout: tokyo247.mat lists .jpg cutouts that exist as .png; queries in root/query/."""
    root = tmp_path / "tokyo247"
    pos = [(381418.231, 3946450.428), (381418.302, 3946224.781), (381418.317, 3946898.392)]
    db_names, utm_db = [], []
    for (e, n), pano in zip(pos, PANOS):
        for yaw in range(0, 360, 30):
            db_names.append(f"03814/{e:.3f}_{n:.3f}/{pano}_012_{yaw:03d}.jpg")
            utm_db.append((e, n))
    q_names = [f"247query_v3/{i:05d}.jpg" for i in (10, 11, 12, 13, 14, 15)]
    utm_q = [pos[0]] * 3 + [pos[2]] * 3
    db = DbStruct("test", db_names, np.array(utm_db), q_names, np.array(utm_q), 25.0, 625.0, 100.0)
    save_dbstruct(db, root / "datasets" / "tokyo247.mat")
    for i, n in enumerate(db_names):
        write_image((root / n).with_suffix(".png"), i)
    for i, n in enumerate(q_names):
        write_image(root / "query" / n, 500 + i, hw=(24, 18))
    return root, db


@pytest.fixture
def tokyotm_root(tmp_path: Path):
    """TokyoTM: 12-field dbStruct with time stamps; images under root for both sets."""
    root = tmp_path / "tokyoTM"
    db_names = [f"00001/{PANOS[0]}_012_{y:03d}.png" for y in (0, 30)] + [f"00002/{PANOS[1]}_012_000.png"]
    q_names = [f"00003/{PANOS[2]}_012_000.png"]
    db = DbStruct("train", db_names, np.array([[1.0, 2.0], [1.0, 2.0], [50.0, 2.0]]), q_names,
                  np.array([[3.0, 2.0]]), 25.0, 625.0, 100.0,
                  db_time_stamp=np.array([200801.0, 200801.0, 201003.0]), q_time_stamp=np.array([201306.0]))
    save_dbstruct(db, root / "tokyoTM_train.mat")
    for i, n in enumerate(db_names + q_names):
        write_image(root / n, i)
    return root, db


def utm_name(e: float, n: float, note: str = "") -> str:
    """deep-visual-geo-localization-benchmark name with all 14 fields."""
    return (f"@{e:.2f}@{n:.2f}@17@T@40.44@-79.99@pano{int(e)}@0@90@0@0@@201108@{note}@.jpg")


@pytest.fixture
def utm_root(tmp_path: Path):
    root = tmp_path / "pitts30k_gmberton"
    db_pos = [(585000.0, 4477000.0), (585010.0, 4477000.0), (585200.0, 4477300.0)]
    q_pos = [(585002.5, 4477001.0), (585199.0, 4477290.0)]
    for i, (e, n) in enumerate(db_pos):
        write_image(root / "images" / "test" / "database" / utm_name(e, n), i)
    for i, (e, n) in enumerate(q_pos):
        write_image(root / "images" / "test" / "queries" / "sub" / utm_name(e, n, "q"), 50 + i)
    return root, np.array(db_pos), np.array(q_pos)
