"""Place-recognition datasets as :class:`PlaceSource` (image paths + UTM positions).

Supported layouts
-----------------
Pittsburgh 30k / 250k and the synthetic city (:func:`load_pitts`)::

    root/
      datasets/pitts30k_{train,val,test}.mat     NetVLAD dbStruct (10 fields)
      000/000000_pitch1_yaw1.jpg ...             database images, named as in dbImageFns
      queries_real/000/000000_pitch1_yaw1.jpg    query images, named as in qImageFns

Tokyo 24/7 (:func:`load_tokyo247`)::

    root/
      datasets/tokyo247.mat                      dbStruct (10 fields); database names end in .jpg
      03814/381418.231_3946450.428/<pano>_012_000.png   ... but the files are .png
      query/247query_v3/00010.jpg                queries (``queries_dir``)

TokyoTM (:func:`load_tokyotm`): ``tokyoTM_{train,val}.mat`` (12 fields, with time stamps),
database and query images both under ``root`` (``queries_dir=""``).

deep-visual-geo-localization-benchmark (:func:`load_utm_folders`)::

    root/images/{train,val,test}/{database,queries}/**/@east@north@zone@letter@lat@lon@pano@tile@heading@pitch@roll@height@timestamp@note@.jpg

Every loader raises one :class:`~src.utils.errors.DataError` naming the missing or malformed
path and showing the expected layout.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from src.data.dbstruct import DbStruct, load_dbstruct
from src.data.ground_truth import as_positions
from src.data import tokyo as _tokyo
from src.utils.errors import DataError

IMAGE_EXTS = (".jpg", ".jpeg", ".png", ".JPG", ".JPEG", ".PNG")

PITTS_LAYOUT = ("root/datasets/<name>.mat (NetVLAD dbStruct), database images root/<dbImageFns>, "
                "queries root/<queries_dir>/<qImageFns>")
TOKYO_LAYOUT = ("root/datasets/tokyo247.mat (dbStruct), database root/<dbImageFns> (.jpg listed, .png on disk), "
                "queries root/<queries_dir>/<qImageFns>")
TOKYOTM_LAYOUT = "root/tokyoTM_{train,val}.mat (12-field dbStruct), images root/<dbImageFns|qImageFns>"
UTM_LAYOUT = ("root/images/<split>/database/**/@east@north@...@.jpg and "
              "root/images/<split>/queries/**/@east@north@...@.jpg")


@dataclass
class PlaceSource:
    """One evaluation / training split: database and query images with UTM positions.

    Attributes
    ----------
    name : human-readable split name, e.g. ``"pitts30k_test"``.
    db_paths, q_paths : absolute image paths.
    utm_db, utm_q : (N, 2) / (M, 2) float64 easting, northing in metres.
    pos_dist_thr : evaluation positives radius (25 m in all public protocols).
    train_pos_thr : training positives radius (NetVLAD ``sqrt(nonTrivPosDistSqThr)`` = 10 m).
    q_conditions : optional per-query condition label (``"day"``/``"sunset"``/``"night"``).
    db_panorama : optional (N,) int panorama id for 12-cutout NMS (Tokyo); None = no NMS.
    db_time, q_time : optional time stamps (TokyoTM); not used by evaluation.
    """

    name: str
    db_paths: list[str]
    q_paths: list[str]
    utm_db: np.ndarray
    utm_q: np.ndarray
    pos_dist_thr: float = 25.0
    train_pos_thr: float = 10.0
    q_conditions: list[str] | None = None
    db_panorama: np.ndarray | None = None
    db_time: np.ndarray | None = field(default=None, repr=False)
    q_time: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.db_paths = [str(p) for p in self.db_paths]
        self.q_paths = [str(p) for p in self.q_paths]
        self.utm_db = as_positions(self.utm_db, f"{self.name}: utm_db")
        self.utm_q = as_positions(self.utm_q, f"{self.name}: utm_q")
        if len(self.db_paths) != len(self.utm_db):
            raise ValueError(f"{self.name}: {len(self.db_paths)} database paths but {len(self.utm_db)} positions")
        if len(self.q_paths) != len(self.utm_q):
            raise ValueError(f"{self.name}: {len(self.q_paths)} query paths but {len(self.utm_q)} positions")
        if self.q_conditions is not None and len(self.q_conditions) != len(self.q_paths):
            raise ValueError(f"{self.name}: {len(self.q_conditions)} query conditions for {len(self.q_paths)} queries")
        if self.db_panorama is not None:
            self.db_panorama = np.asarray(self.db_panorama, dtype=np.int64).ravel()
            if len(self.db_panorama) != len(self.db_paths):
                raise ValueError(f"{self.name}: db_panorama has {len(self.db_panorama)} entries for "
                                 f"{len(self.db_paths)} database images")

    @property
    def num_db(self) -> int:
        return len(self.db_paths)

    @property
    def num_queries(self) -> int:
        return len(self.q_paths)

    def subset(self, db: Sequence[int] | None = None, q: Sequence[int] | None = None,
               name: str | None = None) -> "PlaceSource":
        """A copy restricted to the given database / query indices (``None`` keeps all)."""
        dbi = np.arange(self.num_db) if db is None else np.asarray(db, dtype=np.int64)
        qi = np.arange(self.num_queries) if q is None else np.asarray(q, dtype=np.int64)
        return PlaceSource(
            name=name or self.name,
            db_paths=[self.db_paths[i] for i in dbi],
            q_paths=[self.q_paths[i] for i in qi],
            utm_db=self.utm_db[dbi], utm_q=self.utm_q[qi],
            pos_dist_thr=self.pos_dist_thr, train_pos_thr=self.train_pos_thr,
            q_conditions=None if self.q_conditions is None else [self.q_conditions[i] for i in qi],
            db_panorama=None if self.db_panorama is None else self.db_panorama[dbi],
            db_time=None if self.db_time is None else self.db_time[dbi],
            q_time=None if self.q_time is None else self.q_time[qi],
        )


# ----------------------------------------------------------------------------------- helpers
def _resolve_mat(mat_path: str | Path, root: Path, layout: str, subdirs: Sequence[str] = ("datasets",)) -> Path:
    """``mat_path`` as given, else relative to ``root`` or ``root/datasets``."""
    p = Path(mat_path)
    cands = [p] if p.is_absolute() else [p, root / p] + [root / s / p for s in subdirs]
    for c in cands:
        if c.is_file():
            return c
    if p.is_absolute():
        raise DataError(p, "dbStruct .mat file not found", layout)
    raise DataError(p, "dbStruct .mat file not found (also looked under "
                       + ", ".join(str(c.parent) for c in cands[1:]) + ")", layout)


def _check_root(root: str | Path, layout: str) -> Path:
    root = Path(root).expanduser()
    if not root.is_dir():
        raise DataError(root, "dataset root folder not found", layout)
    return root.resolve()


def _join(base: Path, name: str) -> Path:
    name = str(name).replace("\\", "/").lstrip("/")
    if name.startswith("./"):
        name = name[2:]
    return base / name


def _resolve_files(names: Sequence[str], base: Path, what: str, layout: str, check: bool,
                   alt_exts: Sequence[str] = ()) -> list[str]:
    """Absolute paths for ``names`` under ``base``.

    With ``alt_exts`` a listed ``a.jpg`` may exist on disk as ``a.png`` etc. With ``check`` every
    file is resolved individually and a missing one raises; without it the first file decides
    the extension for all.
    """
    paths = [_join(base, n) for n in names]
    if not paths:
        return []

    def variants(p: Path) -> list[Path]:
        return [p] + [p.with_suffix(e) for e in alt_exts if e != p.suffix]

    if not check:
        if alt_exts and not paths[0].is_file():
            for v in variants(paths[0])[1:]:
                if v.is_file():
                    return [str(p.with_suffix(v.suffix)) for p in paths]
        return [str(p) for p in paths]
    if not base.is_dir():
        raise DataError(base, f"{what} image folder not found", layout)
    out: list[str] = []
    missing: list[Path] = []
    for p in paths:
        if p.is_file():
            out.append(str(p))
            continue
        for v in variants(p)[1:]:
            if v.is_file():
                out.append(str(v))
                break
        else:
            missing.append(p)
            out.append(str(p))
    if missing:
        raise DataError(missing[0], f"{what} image not found ({len(missing)} of {len(paths)} {what} images "
                                    "missing; first shown)", layout)
    return out


def _query_base(root: Path, queries_dir: str | None, first_name: str | None) -> Path:
    """``root/queries_dir``, or ``root`` when the query names already include that folder."""
    if not queries_dir:
        return root
    base = root / queries_dir
    if first_name is not None and not _join(base, first_name).is_file() and _join(root, first_name).is_file():
        return root
    return base


def _conditions_from_pattern(q_names: Sequence[str], pattern: str | None, mat: Path) -> list[str] | None:
    if pattern is None:
        return None
    rx = re.compile(pattern)
    if rx.groups < 1:
        raise ValueError(f"condition_pattern {pattern!r} needs one capture group")
    out = []
    for n in q_names:
        m = rx.search(os.path.basename(str(n)))
        if m is None:
            raise DataError(mat, f"query name {n!r} does not match condition_pattern {pattern!r}")
        out.append(m.group(1))
    return out


def _train_thr(db: DbStruct) -> float:
    return float(np.sqrt(db.non_triv_pos_dist_sq_thr))


# ----------------------------------------------------------------------------------- loaders
def load_pitts(mat_path: str | Path, root: str | Path, queries_dir: str = "queries_real",
               condition_pattern: str | None = None, check_files: bool = True,
               name: str | None = None) -> PlaceSource:
    """Pittsburgh 30k/250k split (and the synthetic city, same layout) from a NetVLAD dbStruct.

    Parameters
    ----------
    mat_path : the ``.mat``; a relative path is tried as given, under ``root`` and under
        ``root/datasets`` (e.g. ``"pitts30k_test.mat"``).
    root : dataset root; database images are ``root/<dbImageFns>``.
    queries_dir : query folder below ``root`` (``"queries_real"``); if the first query is not
        found there but directly under ``root`` (names that already include the folder), ``root``
        is used.
    condition_pattern : optional regex with one group applied (``re.search``) to each query file
        name to obtain ``q_conditions``, e.g. ``r"_(day|sunset|night)\\.[a-z]+$"``.
    check_files : verify that every image exists (one ``stat`` per image).
    name : split name; default the .mat stem.
    """
    root = _check_root(root, PITTS_LAYOUT)
    mat = _resolve_mat(mat_path, root, PITTS_LAYOUT)
    db = load_dbstruct(mat)
    db_paths = _resolve_files(db.db_image_fns, root, "database", PITTS_LAYOUT, check_files)
    q_base = _query_base(root, queries_dir, db.q_image_fns[0] if db.q_image_fns else None)
    q_paths = _resolve_files(db.q_image_fns, q_base, "query", PITTS_LAYOUT, check_files)
    return PlaceSource(
        name=name or mat.stem, db_paths=db_paths, q_paths=q_paths, utm_db=db.utm_db, utm_q=db.utm_q,
        pos_dist_thr=db.pos_dist_thr, train_pos_thr=_train_thr(db),
        q_conditions=_conditions_from_pattern(db.q_image_fns, condition_pattern, mat),
    )


def load_tokyo247(mat_path: str | Path, root: str | Path, queries_dir: str = "query",
                  check_files: bool = True, name: str = "tokyo247") -> PlaceSource:
    """Tokyo 24/7 from ``tokyo247.mat``.

    Database files are listed as ``.jpg`` but stored as ``.png``; whichever exists is used.
    Queries are looked up under ``root/<queries_dir>`` and, failing that, directly under ``root``.
    ``q_conditions`` follows the original protocol on the query *file number* n:
    ``n % 3 == 1`` day, ``2`` sunset, ``0`` night (see :mod:`src.data.tokyo`).
    ``db_panorama`` is parsed from the ``<panoid>_<pitch>_<yaw>`` database names (12 cutouts each).
    """
    root = _check_root(root, TOKYO_LAYOUT)
    mat = _resolve_mat(mat_path, root, TOKYO_LAYOUT)
    db = load_dbstruct(mat)
    if db.is_tokyotm:
        raise DataError(mat, "this is a 12-field TokyoTM dbStruct; use load_tokyotm", TOKYO_LAYOUT)
    alt = (".png", ".jpg", ".jpeg")
    db_paths = _resolve_files(db.db_image_fns, root, "database", TOKYO_LAYOUT, check_files, alt)
    q_base = _query_base(root, queries_dir, db.q_image_fns[0] if db.q_image_fns else None)
    q_paths = _resolve_files(db.q_image_fns, q_base, "query", TOKYO_LAYOUT, check_files, alt)
    return PlaceSource(
        name=name, db_paths=db_paths, q_paths=q_paths, utm_db=db.utm_db, utm_q=db.utm_q,
        pos_dist_thr=db.pos_dist_thr, train_pos_thr=_train_thr(db),
        q_conditions=_tokyo.query_conditions(db.q_image_fns),
        db_panorama=_tokyo.panorama_ids(db.db_image_fns, db.utm_db),
    )


def load_tokyotm(mat_path: str | Path, root: str | Path, queries_dir: str = "",
                 check_files: bool = True, name: str | None = None) -> PlaceSource:
    """TokyoTM (Tokyo Time Machine) split from the 12-field ``tokyoTM_{train,val}.mat``.

    Database and query images live under the same ``root`` (``queries_dir=""``); time stamps go
    to ``db_time`` / ``q_time``. Panorama ids are parsed like Tokyo 24/7 when the names allow.
    """
    root = _check_root(root, TOKYOTM_LAYOUT)
    mat = _resolve_mat(mat_path, root, TOKYOTM_LAYOUT)
    db = load_dbstruct(mat)
    alt = (".png", ".jpg", ".jpeg")
    db_paths = _resolve_files(db.db_image_fns, root, "database", TOKYOTM_LAYOUT, check_files, alt)
    q_base = _query_base(root, queries_dir, db.q_image_fns[0] if db.q_image_fns else None)
    q_paths = _resolve_files(db.q_image_fns, q_base, "query", TOKYOTM_LAYOUT, check_files, alt)
    return PlaceSource(
        name=name or mat.stem, db_paths=db_paths, q_paths=q_paths, utm_db=db.utm_db, utm_q=db.utm_q,
        pos_dist_thr=db.pos_dist_thr, train_pos_thr=_train_thr(db),
        db_panorama=_tokyo.panorama_ids(db.db_image_fns, db.utm_db),
        db_time=db.db_time_stamp, q_time=db.q_time_stamp,
    )


def parse_utm_name(path: str | Path) -> tuple[float, float]:
    """(easting, northing) from a ``@east@north@zone@letter@lat@lon@...@.jpg`` file name.

    A name without two numeric fields raises ``ValueError``; numeric but non-finite ones
    (``@nan@inf@``) raise :class:`DataError` naming the file. The zone and the band letter are read
    by :func:`parse_utm_zone`.
    """
    parts = os.path.basename(str(path)).split("@")
    if len(parts) < 3:
        raise ValueError("name does not start with @easting@northing@")
    east, north = float(parts[1]), float(parts[2])
    if not (np.isfinite(east) and np.isfinite(north)):
        raise DataError(path, f"@UTM file name: easting/northing ({parts[1]}, {parts[2]}) are not finite")
    return east, north


_UTM_ZONE = re.compile(r"^\s*(\d{1,2})\s*([A-Za-z]?)\s*$")
_SOUTH_BANDS, _NORTH_BANDS = "CDEFGHJKLM", "NPQRSTUVWX"


def parse_utm_zone(path: str | Path) -> tuple[int | None, str | None]:
    """(zone 1..60, hemisphere ``"N"``/``"S"``) from the third and fourth fields of an ``@UTM`` name
    (``@east@north@32@U@...``, also ``@east@north@32U@...``); the hemisphere follows the latitude band
    letter (``N`` .. ``X`` north, ``C`` .. ``M`` south). A field that is absent or not a zone / band gives
    None (``@east@north@.jpg`` is ``(None, None)``)."""
    parts = os.path.basename(str(path)).split("@")
    m = _UTM_ZONE.match(parts[3]) if len(parts) > 3 else None
    zone = int(m.group(1)) if m and 1 <= int(m.group(1)) <= 60 else None
    band = (m.group(2) if m and m.group(2) else parts[4].strip() if len(parts) > 4 else "").upper()
    hemi = "N" if len(band) == 1 and band in _NORTH_BANDS else "S" if len(band) == 1 and band in _SOUTH_BANDS else None
    return zone, hemi


def _zone_label(zone: int | None, hemi: str | None) -> str:
    return f"{'?' if zone is None else zone}{hemi or ''}"


def check_utm_zones(where: str | Path | None, what: str, paths: Sequence[str | Path], show=os.path.basename) -> None:
    """One :class:`DataError` line (``where: what: ...``, the two images shown with ``show``) when the
    ``@UTM`` names ``paths`` carry more than one UTM zone or hemisphere: eastings/northings of different
    zones are not one metric frame. Names without a zone / band letter are not compared."""
    ref_zone = ref_hemi = None   # the first image with a zone, with a hemisphere: (path, zone, hemi)
    for path in paths:
        zone, hemi = parse_utm_zone(path)
        other = None
        if zone is not None:
            ref_zone = ref_zone or (path, zone, hemi)
            other = ref_zone if zone != ref_zone[1] else None
        if hemi is not None and other is None:
            ref_hemi = ref_hemi or (path, zone, hemi)
            other = ref_hemi if hemi != ref_hemi[2] else None
        if other is not None:
            raise DataError(where, f"{what}: @UTM names span UTM zones {_zone_label(*other[1:])} ({show(other[0])}) "
                                   f"and {_zone_label(zone, hemi)} ({show(path)}); distances across zones are not "
                                   "metric -- use one zone (re-project) or a CSV of positions")


def _list_images(folder: Path) -> list[Path]:
    """Image files under ``folder`` (recursively, sorted by path) as :func:`src.data.folders.list_images`
    finds them: every suffix of :data:`~src.data.folders.IMAGE_SUFFIXES` in any case (``.Jpg``,
    ``.webp``, ``.tif``), folder links followed (each real folder once), hidden files and folders (a
    name starting with ``.``, e.g. macOS ``._x.jpg`` AppleDouble files) skipped."""
    from src.data.folders import list_images

    return sorted(p for p in list_images(folder) if p.is_file())


def load_utm_folders(root: str | Path, split: str, name: str | None = None,
                     pos_dist_thr: float = 25.0, train_pos_thr: float = 10.0) -> PlaceSource:
    """A split of the deep-visual-geo-localization-benchmark layout.

    ``root/images/<split>/{database,queries}/`` (searched recursively, sorted by path); positions
    come from the file names ``@UTM_east@UTM_north@...`` (only the first two fields are needed; names that
    carry a zone and band letter, ``@east@north@17@T@...``, must all be in one zone and hemisphere --
    database and queries together -- else one :class:`DataError` line).
    ``root`` may also be the ``images`` folder itself.
    """
    root = _check_root(root, UTM_LAYOUT)
    base = root / "images" / split
    if not base.is_dir() and (root / split / "database").is_dir():
        base = root / split
    if not base.is_dir():
        raise DataError(base, f"split folder {split!r} not found", UTM_LAYOUT)
    out = {}
    for sub in ("database", "queries"):
        folder = base / sub
        if not folder.is_dir():
            raise DataError(folder, f"'{sub}' folder not found", UTM_LAYOUT)
        files = _list_images(folder)
        if not files:
            from src.data.folders import IMAGE_SUFFIXES

            raise DataError(folder, f"no images found ({'/'.join(IMAGE_SUFFIXES)})", UTM_LAYOUT)
        utm = np.empty((len(files), 2))
        for i, f in enumerate(files):
            try:
                utm[i] = parse_utm_name(f)
            except DataError:
                raise
            except ValueError:
                raise DataError(f, "file name does not carry @easting@northing@ UTM fields", UTM_LAYOUT) from None
        out[sub] = ([str(f) for f in files], utm)
    check_utm_zones(base, "database and queries", out["database"][0] + out["queries"][0],
                    show=lambda f: Path(os.path.relpath(f, base)).as_posix())
    return PlaceSource(
        name=name or f"{root.name}_{split}", db_paths=out["database"][0], q_paths=out["queries"][0],
        utm_db=out["database"][1], utm_q=out["queries"][1], pos_dist_thr=pos_dist_thr,
        train_pos_thr=train_pos_thr,
    )
