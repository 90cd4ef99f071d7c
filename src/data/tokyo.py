"""Tokyo 24/7 dataset facts: query conditions and panorama ids of the database cutouts.

Conventions (checked on the real Tokyo 24/7 name lists in ``../shared/data/vpr``)
--------------------------------------------------------------------------------
Query condition
    The 315 query files of ``247query_v3`` are numbered ``00010.jpg`` ... ``00738.jpg`` (with gaps).
    They come in blocks of 9 images per location (3 viewing directions x 3 times of day) and
    every block starts at a file number ``n`` with ``n % 3 == 1``. The original protocol's rule
    is applied to the **file number** ``n`` parsed from the name (1-based as on disk):
    ``n % 3 == 1`` -> ``"day"``, ``n % 3 == 2`` -> ``"sunset"``, ``n % 3 == 0`` -> ``"night"``.
    When a name carries no number the 1-based position in the query list is used instead
    (identical on the real list, whose first file is ``00010.jpg`` with ``10 % 3 == 1``).

Panorama id
    Database cutouts are named ``<UTMdir>/<easting>_<northing>/<panoid>_<pitch>_<yaw>.png``,
    e.g. ``03814/381418.231_3946450.428/JHVdmPpMNQcjBfR7qsWEtA_012_030.png``: a 22-character
    Google Street View panorama id, pitch ``012`` and yaw ``000``..``330`` in steps of 30 deg.
    The panorama id is everything before the trailing ``_<3 digits>_<3 digits>``; on the real list
    this gives 6,332 panoramas of exactly 12 cutouts each (75,984 images). Names that do not
    follow the pattern fall back to grouping by identical database position.

The retrieval side of the protocol (12-cutout NMS, query resizing) is :mod:`src.retrieval.tokyo`.
"""
from __future__ import annotations

import re
from pathlib import PurePosixPath
from typing import Sequence

import numpy as np

CONDITIONS = ("day", "sunset", "night")
_PANO_RX = re.compile(r"^(?P<pano>.+)_(?P<pitch>\d{3})_(?P<yaw>\d{3})\.[A-Za-z]+$")
_NUM_RX = re.compile(r"(\d+)")


def query_condition(name: str, position: int) -> str:
    """Condition of one Tokyo 24/7 query (see the module docstring for the rule).

    Parameters
    ----------
    name : file name (any path prefix is ignored), e.g. ``"247query_v3/00010.jpg"``.
    position : 0-based position of the query in the list (used only when ``name`` has no number).
    """
    stem = PurePosixPath(str(name).replace("\\", "/")).stem
    m = _NUM_RX.findall(stem)
    n = int(m[-1]) if m else position + 1
    return {1: "day", 2: "sunset", 0: "night"}[n % 3]


def query_conditions(names: Sequence[str]) -> list[str]:
    """:func:`query_condition` for every name of a query list."""
    return [query_condition(n, i) for i, n in enumerate(names)]


def panorama_key(name: str) -> str | None:
    """Panorama id string of a database cutout name, or None if the name has no ``_PPP_YYY`` tail."""
    base = PurePosixPath(str(name).replace("\\", "/")).name
    m = _PANO_RX.match(base)
    return m["pano"] if m else None


def panorama_ids(names: Sequence[str], positions: np.ndarray | None = None) -> np.ndarray:
    """Integer panorama id (0..P-1, in order of first appearance) for every database name.

    If any name does not follow the ``<pano>_<pitch>_<yaw>.<ext>`` pattern and ``positions``
    (N, 2) is given, cutouts are grouped by identical position instead; without positions such
    names raise ``ValueError``.
    """
    keys = [panorama_key(n) for n in names]
    if any(k is None for k in keys):
        if positions is None:
            bad = next(n for n, k in zip(names, keys) if k is None)
            raise ValueError(f"database name {bad!r} carries no panorama id (<pano>_<pitch>_<yaw>.<ext>)")
        pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        _, first, inv = np.unique(pos, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(np.argsort(first))  # relabel by first appearance
        return order[inv.ravel()].astype(np.int64)
    table: dict[str, int] = {}
    return np.asarray([table.setdefault(k, len(table)) for k in keys], dtype=np.int64)
