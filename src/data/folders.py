"""A user's own images: a folder (or one file) of images with optional positions and times.

Positions of an image, in this order of preference:

1. a **CSV beside the images** -- ``name, east, north`` (metres, any metric frame, e.g. UTM) or
   ``name, lat, lon`` (WGS84 degrees); ``name`` is the path relative to the folder or the bare
   file name (as written; else with its surrounding spaces stripped). By default the one ``*.csv``
   at the top of the folder is used (several: pass the file explicitly; ``none``: no CSV); a CSV
   found this way whose header has no position columns (e.g. the ``name,t`` photo-times CSV of
   ``src.localize``) is skipped with a note. CSVs must be UTF-8 text;
2. an **``@UTM`` file name** ``@east@north@...@.jpg`` (deep-visual-geo-localization-benchmark
   convention, :func:`src.data.sources.parse_utm_name`); names that carry a zone and band letter
   (``@east@north@17@T@...``) must all be in one UTM zone and hemisphere, the database and the
   queries together (else one error line naming both zones);
3. **EXIF GPS** (``GPSLatitude`` / ``GPSLongitude``, read with Pillow). A block that says it has no
   fix -- ``GPSStatus`` ``V`` (measurement void), or exactly 0N 0E, as cameras and apps write before
   a fix -- gives no position (the image is kept like one without GPS; the folder summary counts them).

Images without any position are kept (retrievable, never scored). Inside, positions are metres
in a local east/north frame: metric positions are used as given; latitude/longitude are mapped
with :func:`src.utils.geo.wgs84_to_en` around one origin shared by the database and the queries
(the database's first geotagged image unless given; a given one more than
:data:`MAX_ORIGIN_DISTANCE_M` from every image position is refused, e.g. ``[lon, lat]`` swapped). A
folder that mixes metric and latitude/longitude positions is an error (one line naming the folder); a query folder in another
kind of frame than its database (e.g. EXIF GPS phone photos against ``@UTM`` names) is searched
unscored, with a note saying why. Sub-folders reached through symbolic links are followed (each
real folder once).

Image files (:data:`IMAGE_SUFFIXES`, any case): JPEG, PNG, BMP, TIFF, WebP, and AVIF where the installed
Pillow decodes it (HEIC/HEIF where pillow-heif is installed). Phone photos of a format this
installation cannot decode (:func:`unsupported_format`: HEIC/HEIF without pillow-heif, AVIF without a
Pillow that reads it) are never dropped silently: :func:`list_images` leaves them out with one
``[warn]`` line naming how many and an example, and a folder (or a file) with only such images is one
error line saying why.

Times (:func:`exif_datetime`): EXIF ``DateTimeOriginal`` (+ ``SubSecTimeOriginal``; with
``OffsetTimeOriginal`` the time is converted to UTC, without it the wall-clock time is read as
if it were UTC) in seconds since the Unix epoch; without it ``DateTimeDigitized`` or ``DateTime``,
with their own sub-second and offset tags.
"""
from __future__ import annotations

import csv
import datetime as _dt
import io
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from src.utils.errors import DataError

__all__ = ["ImageFolder", "list_images", "read_name_table", "read_positions_csv", "exif_gps", "exif_datetime",
           "load_folder", "to_local", "check_origin", "read_text", "IMAGE_SUFFIXES", "POSITIONS_LAYOUT",
           "unsupported_format", "heif_plugin_installed", "HEIF_SUFFIXES"]


def _pillow_reads_avif() -> bool:
    """The installed Pillow decodes AVIF (Pillow >= 11.3 built with libavif)."""
    try:
        from PIL import features

        return bool(features.check_module("avif"))
    except Exception:  # noqa: BLE001 - an older Pillow: "Unknown module avif"
        return False


def heif_plugin_installed() -> bool:
    """pillow-heif is installed: :func:`src.data.images.load_image` registers its HEIC/HEIF opener."""
    import importlib.util

    try:
        return importlib.util.find_spec("pillow_heif") is not None
    except (ImportError, ValueError):  # pragma: no cover
        return False


HEIF_SUFFIXES = (".heic", ".heif", ".hif")
_AVIF_SUFFIXES = (".avif",)
_READS_AVIF, _READS_HEIF = _pillow_reads_avif(), heif_plugin_installed()
#: image files the loader (:func:`src.data.images.load_image`) decodes in this installation
IMAGE_SUFFIXES = ((".jpg", ".jpeg", ".jfif", ".png", ".bmp", ".tif", ".tiff", ".webp")
                  + (_AVIF_SUFFIXES if _READS_AVIF else ()) + (HEIF_SUFFIXES if _READS_HEIF else ()))
HEIF_UNSUPPORTED = "HEIC/HEIF is not supported (install pillow-heif, or convert the photos to JPEG)"
#: photo formats a folder may hold that this installation cannot decode: suffix -> why (and what to do)
_UNSUPPORTED = {**({} if _READS_HEIF else dict.fromkeys(HEIF_SUFFIXES, HEIF_UNSUPPORTED)),
                **({} if _READS_AVIF else dict.fromkeys(
                    _AVIF_SUFFIXES, "AVIF is not supported by the installed Pillow (Pillow >= 11.3 reads it; "
                                    "or convert the photos to JPEG)"))}


def unsupported_format(path: str | Path) -> str | None:
    """Why an image file of a format this installation cannot decode is not read (e.g. ``.HEIC`` without
    pillow-heif), else None (a supported image, or not an image file at all)."""
    return _UNSUPPORTED.get(Path(path).suffix.lower())


def _left_out_message(files: Sequence[Path], root: Path) -> str:
    """``IMG_0002.HEIC: HEIC/HEIF is not supported (...)``, or ``3 HEIC files (e.g. IMG_0002.HEIC): ...``;
    one part per reason."""
    by: dict[str, list[Path]] = {}
    for f in files:
        by.setdefault(unsupported_format(f) or "not a format it reads", []).append(f)
    parts = []
    for why, fs in by.items():
        try:
            name = fs[0].relative_to(root).as_posix()
        except ValueError:
            name = str(fs[0])
        kinds = "/".join(sorted({f.suffix.lstrip(".").upper() for f in fs}))
        parts.append(f"{name}: {why}" if len(fs) == 1 else f"{len(fs)} {kinds} files (e.g. {name}): {why}")
    return "; ".join(parts)


POSITIONS_LAYOUT = "CSV header 'name,east,north' or 'name,lat,lon'"
_NAME_COLS = ("name", "file", "filename", "image", "path")
_EAST_COLS = ("east", "easting", "x", "utm_east")
_NORTH_COLS = ("north", "northing", "y", "utm_north")
_LAT_COLS = ("lat", "latitude")
_LON_COLS = ("lon", "lng", "long", "longitude")
#: a given ``origin_wgs84`` must lie within this distance (m) of the nearest latitude/longitude image
#: position. The local frame is the tangent plane at the origin: at a distance d from it distances are
#: foreshortened by about (d/R)^2/2 -- 1.2e-4 (3 mm in 25 m) at 100 km, 24 % at 4500 km (a [lon, lat]
#: swap in Europe) -- so a farther origin is a mistake, not a choice of frame.
MAX_ORIGIN_DISTANCE_M = 100_000.0


@dataclass
class ImageFolder:
    """Images of a folder with their positions (before :func:`to_local`: raw values).

    Attributes
    ----------
    root : the folder (for a single file: its parent).
    paths : absolute image paths, sorted by relative name.
    names : paths relative to ``root`` (posix).
    raw : (N, 2) float64 raw position values (east/north or lat/lon), NaN when unknown.
    kind : per image ``"en"`` (metres), ``"ll"`` (lat/lon degrees) or ``""`` (no position).
    source : per image where the position came from: ``"csv"``, ``"utm"``, ``"exif"`` or ``""``.
    xy : (N, 2) local east/north metres after :func:`to_local` (NaN when unknown).
    csv_path : the positions CSV used, if any.
    void_gps : images whose EXIF GPS block says it has no fix (``GPSStatus`` V or 0N 0E), kept without
        a position.
    """

    root: Path
    paths: list[str]
    names: list[str]
    raw: np.ndarray
    kind: list[str]
    source: list[str]
    xy: np.ndarray | None = None
    csv_path: Path | None = None
    unmatched_csv_rows: int = 0
    origin_wgs84: tuple[float, float] | None = None
    notes: list[str] = field(default_factory=list)
    void_gps: int = 0

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def has_position(self) -> np.ndarray:
        """(N,) bool: the image has a position."""
        return np.array([k != "" for k in self.kind], dtype=bool)

    def summary(self, what: str) -> str:
        """One line: how many images, how many with a position and from where (then one line per note:
        a CSV skipped, query positions left unscored)."""
        n, pos = len(self), int(self.has_position.sum())
        by = {s: self.source.count(s) for s in ("csv", "utm", "exif") if self.source.count(s)}
        src = ", ".join(f"{v} from {k}" for k, v in by.items())
        line = f"{what}: {n} images in {self.root}, {pos} with a position" + (f" ({src})" if src else "")
        if pos < n:
            line += f"; {n - pos} without a position (retrievable, not scored)"
        if self.void_gps:
            line += (f"; {self.void_gps} of them with an EXIF GPS block that has no fix (GPSStatus V or 0N 0E), "
                     "read as no position")
        if self.unmatched_csv_rows:
            line += f"; {self.unmatched_csv_rows} rows of {self.csv_path} name no image"
        return "\n".join([line, *(f"note: {n}" for n in self.notes)])


def list_images(folder: str | Path, left_out: list[Path] | None = None) -> list[Path]:
    """Image files under ``folder`` (recursively, sorted; hidden files and folders skipped).

    Folder links are followed (paths keep the link's name); a real folder reached twice (a link
    loop, or two links to one folder) is listed once: under its own path when it is also reached
    without a link, else under the first link in sorted order.

    Photos of a format this installation cannot decode (:func:`unsupported_format`, e.g. ``.HEIC``
    without pillow-heif) are not listed: they are appended to ``left_out`` when it is given (the caller
    says so), else one ``[warn]`` line on stderr names how many and one of them."""
    folder = Path(folder)
    out = []
    plain: set[str] = set()      # folders reached without following a link: listed by their own path
    for dirpath, dirnames, _ in os.walk(folder):
        plain.add(dirpath)
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
    plain_real = {os.path.realpath(d) for d in plain}
    seen: set[str] = set()
    unread: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen or (dirpath not in plain and real in plain_real):
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for f in filenames:
            if f.startswith("."):
                continue
            if Path(f).suffix.lower() in IMAGE_SUFFIXES:
                out.append(Path(dirpath) / f)
            elif unsupported_format(f):
                unread.append(Path(dirpath) / f)
    unread.sort(key=lambda p: p.relative_to(folder).as_posix())
    if left_out is not None:
        left_out.extend(unread)
    elif unread:
        print(f"[warn] {folder}: {len(unread)} photo(s) left out, of a format it cannot read: "
              f"{_left_out_message(unread, folder)}", file=sys.stderr)
    return sorted(out, key=lambda p: p.relative_to(folder).as_posix())


def read_text(path: str | Path, layout: str | None = None) -> str:
    """The text of a UTF-8 file (a leading byte-order mark dropped); one :class:`DataError` line naming
    the file when it cannot be read or is not UTF-8 (``not UTF-8 text (byte 0xe9 at offset 19); save
    it as UTF-8``)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(path, f"cannot read ({exc.strerror or exc})", layout) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:   # exc.object: the bytes after a byte-order mark
        offset = exc.start + len(data) - len(exc.object)
        raise DataError(path, f"not UTF-8 text (byte 0x{data[offset]:02x} at offset {offset}); "
                              "save it as UTF-8", layout) from None


def _csv_rows(path: Path, layout: str) -> list[tuple[int, list[str]]]:
    """(line number in the file where the row starts, row) of every row of a UTF-8 CSV."""
    reader = csv.reader(io.StringIO(read_text(path, layout), newline=""))
    numbered, last = [], 0
    try:
        for r in reader:
            numbered.append((last + 1, r))
            last = reader.line_num
    except csv.Error as exc:
        raise DataError(path, f"line {last + 1}: not readable as CSV ({exc})", layout) from None
    return numbered


def read_name_table(path: str | Path, columns: dict[str, Sequence[str]], layout: str) -> dict[str, list]:
    """Read a CSV with a header into ``{"name": [...], <col>: [float, ...]}``.

    ``columns`` maps output keys to accepted header names (case-insensitive); the first column
    whose header is a name column gives ``name``. Raises :class:`DataError` (naming the file and
    the line) for a missing header column or a value that is not a number. Blank rows are
    skipped; line numbers in errors are the file's own (blank rows counted).
    """
    return _read_name_table(path, columns, layout)[0]


def _read_name_table(path: str | Path, columns: dict[str, Sequence[str]],
                     layout: str, strip_names: bool = True) -> tuple[dict[str, list], list[int]]:
    """:func:`read_name_table` plus the file line number of each data row (``strip_names=False``:
    the names as written, spaces kept)."""
    path = Path(path)
    # line numbers are counted before blank rows are dropped
    numbered = [(n, r) for n, r in _csv_rows(path, layout) if r and any(c.strip() for c in r)]
    rows = [r for _, r in numbered]
    if not rows:
        raise DataError(path, "empty CSV", layout)
    header = [h.strip().lower() for h in rows[0]]

    def col(names: Sequence[str]) -> int | None:
        for n in names:
            if n in header:
                return header.index(n)
        return None

    name_i = col(_NAME_COLS)
    if name_i is None:
        raise DataError(path, f"no name column in the header {rows[0]}", layout)
    idx = {}
    for key, names in columns.items():
        i = col(names)
        if i is None:
            raise DataError(path, f"header {rows[0]} has no '{names[0]}' column", layout)
        idx[key] = i
    out: dict[str, list] = {"name": [], **{k: [] for k in columns}}
    lines = [n for n, _ in numbered[1:]]
    for lineno, r in numbered[1:]:
        if len(r) <= max([name_i, *idx.values()]):
            raise DataError(path, f"line {lineno} has {len(r)} fields, expected {len(header)}", layout)
        out["name"].append((r[name_i].strip() if strip_names else r[name_i]).replace("\\", "/"))
        for k, i in idx.items():
            try:
                v = float(r[i])
            except ValueError:
                raise DataError(path, f"line {lineno}: {k} value {r[i]!r} is not a number", layout) from None
            if not np.isfinite(v):
                raise DataError(path, f"line {lineno}: {k} value {r[i]!r} is not finite", layout)
            out[k].append(v)
    return out, lines


def _csv_header(path: Path) -> list[str]:
    """The header of a CSV, lower-case: its first non-blank row, as :func:`read_name_table` reads it."""
    first = next((r for _, r in _csv_rows(path, POSITIONS_LAYOUT) if any(c.strip() for c in r)), [])
    return [h.strip().lower() for h in first]


def _names_position_columns(header: Sequence[str]) -> bool:
    """The header names at least one east/north or lat/lon column (also inside one cell of a CSV written
    with another delimiter, ``name;east;north``): meant as a positions CSV, even if malformed."""
    import re

    words = set(re.split(r"[\s,;|]+", " ".join(header)))
    return any(w in words for w in (*_EAST_COLS, *_NORTH_COLS, *_LAT_COLS, *_LON_COLS))


def read_positions_csv(path: str | Path, strip_names: bool = True) -> tuple[str, dict[str, tuple[float, float]]]:
    """``("en" | "ll", {name: (a, b)})`` from a ``name,east,north`` or ``name,lat,lon`` CSV
    (``strip_names=False``: the names as written, surrounding spaces kept)."""
    path = Path(path)
    header = _csv_header(path)
    if any(c in header for c in _LAT_COLS) and any(c in header for c in _LON_COLS):
        kind, (table, lines) = "ll", _read_name_table(path, {"lat": _LAT_COLS, "lon": _LON_COLS}, POSITIONS_LAYOUT,
                                                      strip_names)
        a, b = table["lat"], table["lon"]
        for lineno, la, lo in zip(lines, a, b):
            if not (-90 <= la <= 90 and -180 <= lo <= 180):
                raise DataError(path, f"line {lineno}: lat/lon ({la}, {lo}) out of range", POSITIONS_LAYOUT)
    else:
        kind, (table, lines) = "en", _read_name_table(path, {"east": _EAST_COLS, "north": _NORTH_COLS},
                                                      POSITIONS_LAYOUT, strip_names)
        a, b = table["east"], table["north"]
    pos: dict[str, tuple[float, float]] = {}
    for lineno, n, a, b in zip(lines, table["name"], a, b):
        if n in pos:
            raise DataError(path, f"line {lineno}: image {n!r} is listed twice", POSITIONS_LAYOUT)
        pos[n] = (a, b)
    return kind, pos


def _ratio(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError, ZeroDivisionError):
        num, den = v
        return float(num) / float(den)


def _exif_ifd(path: str | Path, tag: int):
    """``(exif, its sub-IFD tag or {})`` of an image; ``(None, {})`` when it has no readable EXIF.
    The sub-IFD is read while the file is open: for a TIFF, get_ifd reads it from the file."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            exif = im.getexif()
            try:
                return exif, exif.get_ifd(tag) or {}
            except Exception:  # noqa: BLE001
                return exif, {}
    except Exception:  # noqa: BLE001 - unreadable files fail later, when decoded, with a clear line
        return None, {}


def exif_gps(path: str | Path) -> tuple[float, float] | None:
    """(lat, lon) in degrees from the EXIF GPS block of an image, or None (also for a block without a
    fix: ``GPSStatus`` V, or exactly 0N 0E)."""
    ll = _exif_gps(path)
    return None if ll == "void" else ll


def _exif_gps(path: str | Path) -> tuple[float, float] | str | None:
    """:func:`exif_gps`, but ``"void"`` for a GPS block that says it has no fix: ``GPSStatus`` (tag 9)
    ``V`` (measurement void), or latitude and longitude both exactly 0 (what cameras and apps write
    before a fix)."""
    _, gps = _exif_ifd(path, 0x8825)
    if not gps or 2 not in gps or 4 not in gps:
        return None
    status = gps.get(9)
    if isinstance(status, bytes):
        status = status.decode("ascii", "replace")
    if str(status or "").strip().strip("\x00").upper().startswith("V"):
        return "void"
    try:
        lat = sum(_ratio(x) / 60 ** i for i, x in enumerate(gps[2]))
        lon = sum(_ratio(x) / 60 ** i for i, x in enumerate(gps[4]))
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    if str(gps.get(1, "N")).strip().upper().startswith("S"):
        lat = -lat
    if str(gps.get(3, "E")).strip().upper().startswith("W"):
        lon = -lon
    if not (np.isfinite(lat) and np.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        return None
    if lat == 0 and lon == 0:
        return "void"
    return float(lat), float(lon)


#: EXIF date tags in order of preference, each with its own sub-second and UTC-offset tags:
#: DateTimeOriginal (SubSecTimeOriginal, OffsetTimeOriginal), DateTimeDigitized (SubSecTimeDigitized,
#: OffsetTimeDigitized), DateTime of IFD0 (SubSecTime, OffsetTime)
_DATE_TAGS = ((36867, 37521, 36881), (36868, 37522, 36882), (306, 37520, 36880))


def exif_datetime(path: str | Path) -> float | None:
    """EXIF ``DateTimeOriginal`` -- else ``DateTimeDigitized``, else ``DateTime`` -- with the
    sub-seconds and UTC offset belonging to that tag (if present), as Unix seconds, or None."""
    exif, sub = _exif_ifd(path, 0x8769)
    if exif is None:
        return None
    for date_tag, subsec_tag, offset_tag in _DATE_TAGS:
        text = (exif if date_tag == 306 else sub).get(date_tag)
        if text:
            break
    else:
        return None
    try:
        t = _dt.datetime.strptime(str(text).strip().rstrip("\x00"), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None
    frac = str(sub.get(subsec_tag, "") or "").strip().rstrip("\x00")
    off = str(sub.get(offset_tag, "") or "").strip().rstrip("\x00")
    tz = _dt.timezone.utc
    if len(off) == 6 and off[0] in "+-" and off[3] == ":":
        try:
            sign = 1 if off[0] == "+" else -1
            tz = _dt.timezone(sign * _dt.timedelta(hours=int(off[1:3]), minutes=int(off[4:6])))
        except ValueError:
            pass
    sec = t.replace(tzinfo=tz).timestamp()
    if frac.isdigit():
        sec += int(frac) / 10 ** len(frac)
    return float(sec)


def _find_csv(folder: Path) -> Path | None:
    cands = sorted(p for p in folder.glob("*.csv") if p.is_file() and not p.name.startswith("."))
    if len(cands) > 1:
        raise DataError(folder, f"{len(cands)} CSV files ({', '.join(p.name for p in cands)}); "
                                "say which one holds the positions", POSITIONS_LAYOUT)
    return cands[0] if cands else None


def load_folder(path: str | Path, csv_path: str | Path | None = None, use_exif: bool = True,
                what: str = "images", positions: bool = True) -> ImageFolder:
    """List the images of a folder (or one image file) and read their raw positions.

    Parameters
    ----------
    path : folder (searched recursively) or a single image file.
    csv_path : positions CSV; default (None) the single ``*.csv`` at the top of the folder, skipped with a
        note when its header has no position columns; ``"none"``: no CSV.
    use_exif : read EXIF GPS for images with neither a CSV row nor an ``@UTM`` name.
    what : name used in error messages ("database", "queries").
    positions : False lists the images only (no CSV, ``@UTM`` or EXIF positions are read).
    """
    from src.data.sources import check_utm_zones, parse_utm_name

    p = Path(path).expanduser()
    if p.is_file():
        if unsupported_format(p):
            raise DataError(p, f"{what}: {unsupported_format(p)}")
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            raise DataError(p, f"{what}: not an image file", f"one of {', '.join(IMAGE_SUFFIXES)} or a folder")
        root = p.parent.resolve()
        files = [root / p.name]     # a link keeps its own name, as in a folder listing
    elif p.is_dir():
        root = p.resolve()
        left_out: list[Path] = []
        files = list_images(root, left_out)
        if not files and left_out:
            raise DataError(p, f"{what}: no images it can read; {_left_out_message(left_out, root)}")
        if not files:
            raise DataError(p, f"{what}: no images found", f"a folder of {', '.join(IMAGE_SUFFIXES)} files")
        if left_out:  # never dropped silently (a summary of "3 images" would not say that 6 were there)
            print(f"[warn] {what}: {len(left_out)} of {len(files) + len(left_out)} photos in {root} left out, of a "
                  f"format it cannot read: {_left_out_message(left_out, root)}", file=sys.stderr)
    else:
        raise DataError(p, f"{what}: folder or image not found")
    names = [f.relative_to(root).as_posix() for f in files]
    n = len(files)
    raw = np.full((n, 2), np.nan)
    kind, source = [""] * n, [""] * n
    if not positions:
        return ImageFolder(root, [str(f) for f in files], names, raw, kind, source)
    notes: list[str] = []
    no_csv = isinstance(csv_path, str) and csv_path.strip().lower() == "none"
    csv_file = None if no_csv else (Path(csv_path).expanduser() if csv_path else
                                    (_find_csv(root) if p.is_dir() else None))
    if csv_file is not None and not csv_path:     # found, not given: another CSV may sit beside the images
        header = _csv_header(csv_file)
        if not _names_position_columns(header):  # e.g. the name,t photo-times CSV of src.localize
            notes.append(f"{what}: skipped {csv_file.name}, not a positions CSV (" +
                         (f"its header {','.join(header)} has no" if header else "empty, no") +
                         " east/north or lat/lon column)")
            csv_file = None
    unmatched = void = 0
    if csv_file is not None:
        if not csv_file.is_file():
            raise DataError(csv_file, f"{what}: positions CSV not found", POSITIONS_LAYOUT)
        k, table = read_positions_csv(csv_file, strip_names=False)
        by_base: dict[str, list[int]] = {}
        for i, nm in enumerate(names):
            by_base.setdefault(nm.rsplit("/", 1)[-1], []).append(i)
        index = {nm: i for i, nm in enumerate(names)}

        def lookup(nm: str) -> int | None:
            nm = nm[2:] if nm.startswith("./") else nm
            i = index.get(nm)
            if i is None and len(by_base.get(nm, [])) == 1:
                i = by_base[nm][0]
            return i

        row_of: dict[int, str] = {}
        for nm0, ab in table.items():
            i = lookup(nm0)                   # the name as written (" my photo.jpg" is a file name) ...
            if i is None and nm0.strip() != nm0:
                i = lookup(nm0.strip())       # ... else without the spaces around it ("a.jpg, 1, 2")
            if i is None:
                unmatched += 1
                continue
            if i in row_of:  # two rows that name one image differently ("b.png" / "./b.png", "sub/a.png" / "a.png")
                raise DataError(csv_file, f"image {names[i]!r} is listed twice (as {row_of[i]!r} and {nm0!r})",
                                POSITIONS_LAYOUT)
            row_of[i] = nm0
            raw[i], kind[i], source[i] = ab, k, "csv"
    for i, f in enumerate(files):
        if kind[i]:
            continue
        if f.name.startswith("@"):
            try:
                raw[i], kind[i], source[i] = parse_utm_name(f), "en", "utm"
                continue
            except DataError:  # numeric but NaN/inf fields: an error, not "no @UTM name"
                raise
            except ValueError:
                pass
        if use_exif:
            ll = _exif_gps(f)
            if ll == "void":      # no fix: an image without a position, counted in the summary
                void += 1
            elif ll is not None:
                raw[i], kind[i], source[i] = ll, "ll", "exif"
    folder = ImageFolder(root, [str(f) for f in files], names, raw, kind, source, csv_path=csv_file,
                         unmatched_csv_rows=unmatched, notes=notes, void_gps=void)
    kinds = {k for k in kind if k}
    if len(kinds) > 1:
        n_ll = kind.count("ll")
        raise DataError(root, f"{what}: {n_ll} images have latitude/longitude positions and "
                              f"{kind.count('en')} metric ones (east/north or @UTM names); use one kind")
    check_utm_zones(root, what, [f for f, s in zip(files, source) if s == "utm"],
                    show=lambda f: f.relative_to(root).as_posix())
    return folder


def check_origin(origin_wgs84, key: str = "origin_wgs84") -> tuple[float, float] | None:
    """``(lat, lon)`` of a ``[lat, lon]`` origin in degrees (None stays None); one :class:`DataError`
    line naming ``key`` for anything else (one value, NaN, latitude beyond +-90, longitude beyond +-180)."""
    if origin_wgs84 is None:
        return None
    expected = "[lat, lon] in degrees, lat in [-90, 90] and lon in [-180, 180]"
    from collections.abc import Sequence as _Seq

    seq = isinstance(origin_wgs84, (_Seq, np.ndarray)) and not isinstance(origin_wgs84, (str, bytes))
    vals = list(origin_wgs84) if seq else None   # a list, tuple, array or OmegaConf ListConfig
    try:
        ok = vals is not None and len(vals) == 2 and not any(isinstance(v, (bool, str)) for v in vals)
        lat, lon = (float(vals[0]), float(vals[1])) if ok else (math.nan, math.nan)
    except (TypeError, ValueError):
        ok, lat, lon = False, math.nan, math.nan
    if not (ok and math.isfinite(lat) and math.isfinite(lon) and -90 <= lat <= 90 and -180 <= lon <= 180):
        shown = "[" + ", ".join(str(v) for v in vals) + "]" if vals is not None else repr(origin_wgs84)
        raise DataError(None, f"{key}={shown}: expected {expected}")
    return lat, lon


_FRAME_WORDS = {"en": "metres (east/north or @UTM)", "ll": "latitude/longitude"}


def to_local(database: ImageFolder, queries: ImageFolder | None = None,
             origin_wgs84: Sequence[float] | None = None) -> tuple[float, float] | None:
    """Fill ``xy`` (local east/north metres) of the database and the queries in one frame.

    Metric positions are kept as they are; latitude/longitude go through
    :func:`src.utils.geo.wgs84_to_en` around ``origin_wgs84`` (default: the database's first
    geotagged image, else the queries' first). Returns the origin used (None for metric frames).
    A given origin farther than :data:`MAX_ORIGIN_DISTANCE_M` from every latitude/longitude position
    of the two folders raises one :class:`DataError` line naming ``origin_wgs84`` (a ``[lon, lat]``
    swap, as a rule).
    Queries whose positions are in another kind of frame than the database's (latitude/longitude
    against metres: no exact conversion without the projection) lose them -- retrieval needs
    none; they are not scored -- and ``queries.notes`` says why. ``@UTM`` names of the database and
    the queries in different UTM zones or hemispheres raise one :class:`DataError` line.
    """
    from src.data.sources import check_utm_zones
    from src.utils.geo import great_circle_m, wgs84_to_en

    origin_wgs84 = check_origin(origin_wgs84)
    folders = [f for f in (database, queries) if f is not None]
    kinds = [next((k for k in f.kind if k), "") for f in folders]
    db_kind = kinds[0]
    if queries is not None and db_kind and kinds[1] and kinds[1] != db_kind:
        n_pos = int(queries.has_position.sum())
        srcs = sorted({s for s in queries.source if s})
        queries.notes.append(
            f"queries: their positions ({n_pos}, from {'/'.join(srcs)}) are {_FRAME_WORDS[kinds[1]]} but the "
            f"database's are {_FRAME_WORDS[db_kind]}; searched without them, not scored (give both in one "
            "kind of frame, e.g. a name,east,north CSV beside the queries, to score them)")
        queries.raw = np.full((len(queries), 2), np.nan)
        queries.kind, queries.source = [""] * len(queries), [""] * len(queries)
        kinds[1] = ""
    if queries is not None:   # each folder alone was checked by load_folder; here the pair
        check_utm_zones(None, f"{database.root} (database) and {queries.root} (queries)",
                        [p for f in folders for p, s in zip(f.paths, f.source) if s == "utm"])
    origin = None
    if "ll" in kinds:
        if origin_wgs84 is not None:
            origin = origin_wgs84
            ll = np.concatenate([f.raw[np.array(f.kind) == "ll"] for f in folders])
            d = great_circle_m(ll[:, 0], ll[:, 1], origin[0], origin[1])
            j = int(np.argmin(d))
            if d[j] > MAX_ORIGIN_DISTANCE_M:
                raise DataError(None, f"origin_wgs84=[{origin[0]:g}, {origin[1]:g}] is {d[j] / 1000:,.1f} km from the "
                                      f"nearest image position ({ll[j, 0]:.6f}, {ll[j, 1]:.6f}); expected [lat, lon] "
                                      f"within {MAX_ORIGIN_DISTANCE_M / 1000:g} km of the images (is it [lon, lat]?)")
        else:
            ref = folders[kinds.index("ll")]
            origin = tuple(float(v) for v in ref.raw[ref.kind.index("ll")])
    for f in folders:
        f.xy = np.full((len(f), 2), np.nan)
        m = f.has_position
        if not m.any():
            continue
        if f.kind[int(np.flatnonzero(m)[0])] == "ll":
            f.xy[m] = wgs84_to_en(f.raw[m, 0], f.raw[m, 1], origin[0], origin[1])
        else:
            f.xy[m] = f.raw[m]
        f.origin_wgs84 = origin
    return origin
