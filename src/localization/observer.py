"""Beacon frames -> ranked candidate positions (the visual side of the chain).

Three observers share one interface, ``observer(beacons, images) -> list of (K, 2) arrays`` (best
first, local metres), so everything after the candidate list is the same code:

* :class:`ModelVPR` (``vpr=model``): a trained place-recognition checkpoint (any backbone,
  loaded with :func:`src.models.place_model.load_place_model`, as ``src.evaluate`` does)
  describes each frame; exact search (:func:`src.retrieval.search.exact_topk`) over the
  test-split database descriptors; the positions of the top-K database images (dbStruct UTM ->
  local metres). Database descriptors are cached per checkpoint and database.
* :class:`OracleVPR` (``vpr=oracle``): the true position plus ``N(0, noise^2)`` at rank 1, the
  rest near misses around it -- the upper bound.
* :class:`SimulatedVPR` (``vpr=simulated``): the semi-real ablation's candidate simulator
  (:func:`src.localization.semireal.simulate_candidates`) with the database places beyond the 25 m
  recall radius as the confusable places; beacons without database coverage never get the right place
  nor a near miss.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from src.localization.walk import Beacon
from src.utils.cache import prune, touch
from src.utils.errors import DataError

__all__ = ["Database", "load_database", "ModelVPR", "OracleVPR", "SimulatedVPR", "build_observer",
           "beacon_recall"]


@dataclasses.dataclass
class Database:
    """Reference images of the test split: paths and positions (local metres)."""

    paths: list[str]
    xy: np.ndarray
    name: str = "test"

    def key(self) -> str:
        """Fingerprint of the database: names, positions, and the size and mtime of every image file.

        One ``stat`` per image (cheap next to describing it): replacing any image, not only the
        first or the last, changes the key, so stale cached descriptors are never reused.
        """
        h = hashlib.sha1()
        h.update("\n".join(self.paths).encode())
        h.update(np.ascontiguousarray(self.xy, dtype=np.float64).tobytes())
        for p in self.paths:
            try:
                st = Path(p).stat()
                h.update(f"\n{p}:{st.st_size}:{st.st_mtime_ns}".encode())
            except OSError:
                h.update(f"\n{p}:missing".encode())
        return h.hexdigest()[:16]


def load_database(data_root: str | Path, split: str = "test") -> Database:
    """The ``split`` database of a generated synthetic city (``<root>/datasets/synthetic_<split>.mat``)."""
    from src.data.sources import load_pitts
    from src.data.synthetic import UTM_OFFSET

    root = Path(data_root)
    mat = root / "datasets" / f"synthetic_{split}.mat"
    if not mat.is_file():
        raise DataError(mat, "synthetic-city database not found (run the demo or "
                             "`python -m src.data.synthetic` first, or set data.root)")
    src = load_pitts(mat, root, condition_pattern=r"_(day|sunset|night)\.[a-z]+$")
    return Database(list(src.db_paths), src.utm_db - np.asarray(UTM_OFFSET), name=src.name)


def _load_descriptors(path: Path, rows: int, dim: int | None = None) -> np.ndarray | None:
    """The cached ``(rows, dim)`` float database descriptors at ``path``; None when the file is missing,
    cannot be read as a plain ``.npy`` array (truncated, garbage, pickled objects) or has another shape."""
    if not path.is_file():
        return None
    try:
        a = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if not isinstance(a, np.ndarray):  # an .npz archive under the .npy name
        getattr(a, "close", lambda: None)()
        return None
    if a.ndim != 2 or a.shape[0] != rows or a.shape[1] == 0 \
            or (dim is not None and a.shape[1] != dim) or not np.issubdtype(a.dtype, np.floating):
        return None
    return a


class ModelVPR:
    """Top-K retrieval of beacon frames with a trained checkpoint.

    Parameters
    ----------
    ckpt_path : Lightning checkpoint of a place model (any backbone).
    database : the reference images.
    k : candidates per frame (25).
    image_size : (H, W) the frames and database images are resized to (as in evaluation).
    cache_dir : where database descriptors are cached (None: no cache).
    """

    def __init__(self, ckpt_path: str | Path, database: Database, k: int = 25,
                 image_size: Sequence[int] | None = (120, 160), cache_dir: str | Path | None = None,
                 batch_size: int = 64, device: str = "cpu", progress: bool = False):
        import torch

        from src.data.images import make_transform
        from src.models.place_model import load_place_model

        ckpt = Path(ckpt_path)
        if not ckpt.is_file():
            raise DataError(ckpt, "checkpoint not found (ckpt_path=)")
        self.device = torch.device(device)
        self.model = load_place_model(ckpt).to(self.device).eval()
        if self.device.type == "cpu":  # channels_last: the faster CPU layout (python -m src.bench)
            self.model = self.model.to(memory_format=torch.channels_last)
        self.db = database
        self.k = int(k)
        self.transform = make_transform(tuple(image_size) if image_size else None)
        self.batch_size = int(batch_size)
        st = ckpt.stat()
        key = hashlib.sha1(f"{ckpt.resolve()}:{st.st_size}:{st.st_mtime_ns}:{database.key()}:{image_size}".encode())
        cache = Path(cache_dir) / f"{key.hexdigest()[:20]}.npy" if cache_dir else None
        dim = getattr(self.model, "descriptor_dim", None)
        cached = _load_descriptors(cache, len(database.paths), dim) if cache is not None else None
        if cached is not None:
            self.db_desc = cached
            touch(cache)
        else:  # no cache, or an unreadable / truncated / foreign one: computed and (re)written atomically
            from src.retrieval.evaluation import extract_descriptors

            self.db_desc = extract_descriptors(self.model, database.paths, self.transform, batch_size=self.batch_size,
                                               device=self.device, progress=progress, desc="database")
            if cache is not None:
                from src.utils.io import atomic_write_with

                cache.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_with(cache, lambda tmp: np.save(tmp, self.db_desc))
                prune(cache.parent, "*.npy", protect=cache)
        self.name = ckpt.name

    def describe(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(n, D) descriptors of RGB uint8 frames (H, W, 3); any other frame is one ``ValueError`` line."""
        import torch

        for j, im in enumerate(images):  # a float or 4-channel frame would be a wrong descriptor or a torch error
            a = np.asarray(im)
            if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3 or 0 in a.shape:
                raise ValueError(f"ModelVPR: frame {j} must be an RGB uint8 image (H, W, 3), got a {a.dtype} "
                                 f"array of shape {a.shape}")
        out = []
        with torch.inference_mode():
            for i in range(0, len(images), self.batch_size):
                x = torch.stack([self.transform(np.ascontiguousarray(im)) for im in images[i:i + self.batch_size]])
                x = x.to(self.device).contiguous(memory_format=torch.channels_last)
                out.append(self.model(x).float().cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, self.db_desc.shape[1]), np.float32)

    def search(self, desc: np.ndarray) -> np.ndarray:
        """(n, K) database indices, best first."""
        from src.retrieval.search import exact_topk

        _, idx = exact_topk(desc, self.db_desc, min(self.k, len(self.db_desc)))
        return np.asarray(idx)

    def __call__(self, beacons: Sequence[Beacon], images: Sequence[np.ndarray] | None) -> list[np.ndarray]:
        if images is None or len(images) != len(beacons):
            raise ValueError("ModelVPR needs one rendered frame per beacon")
        if not len(beacons):
            return []
        idx = self.search(self.describe(images))
        return [self.db.xy[row].copy() for row in idx]


class OracleVPR:
    """Rank 1 = the true position + ``N(0, noise^2)``; lower ranks near misses (``N(0, spread^2)``)."""

    name = "oracle"

    def __init__(self, noise: float = 1.0, spread: float = 3.0, k: int = 25, seed: int = 0):
        self.noise, self.spread, self.k, self.seed = float(noise), float(spread), int(k), int(seed)

    def __call__(self, beacons: Sequence[Beacon], images: Sequence[np.ndarray] | None = None) -> list[np.ndarray]:
        out = []
        for b in beacons:
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, b.seed, 17]))
            c = b.xy[None] + rng.normal(0, self.spread, (self.k, 2))
            c[0] = b.xy + rng.normal(0, self.noise, 2)
            out.append(c)
        return out


#: a retrieval within this distance of the truth is the right place (the 25 m of every public VPR protocol)
RECALL_RADIUS_M = 25.0


class SimulatedVPR:
    """Lists from :func:`src.localization.semireal.simulate_candidates`; wrong places (and random far
    positions) lie beyond :data:`RECALL_RADIUS_M` of the beacon; uncovered beacons: never the right place
    nor a near miss."""

    name = "simulated"

    def __init__(self, sim: Any, places: np.ndarray, seed: int = 0):
        self.sim = sim
        self.places = np.asarray(places, dtype=np.float64).reshape(-1, 2)
        self.seed = int(seed)
        m = float(sim.area_margin)
        self.bounds = (self.places.min(0) - m, self.places.max(0) + m)

    def __call__(self, beacons: Sequence[Beacon], images: Sequence[np.ndarray] | None = None) -> list[np.ndarray]:
        from src.localization.semireal import simulate_candidates

        out = []
        # a wrong place is one beyond the recall radius (neighbouring database images of the right place
        # would be right by that definition); an uncovered beacon has no database image near it at all,
        # so neither the right place nor near misses
        far = max(float(self.sim.far_min), RECALL_RADIUS_M)
        for b in beacons:
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, b.seed, 19]))
            sim = (dataclasses.replace(self.sim, far_min=far) if b.covered else
                   dataclasses.replace(self.sim, p=0.0, true_in_list=0.0, near_miss_frac=0.0, far_min=far))
            places = self.places[np.linalg.norm(self.places - b.xy, axis=1) > RECALL_RADIUS_M]
            c, _ = simulate_candidates(rng, b.xy, places, sim, self.bounds)
            out.append(c)
        return out


def build_observer(vpr: Any, database: Database | None, seed: int = 0, cache_dir: str | Path | None = None):
    """Observer from the ``vpr`` config node (``kind: model | oracle | simulated``)."""
    kind = str(vpr.get("kind"))
    if kind == "model":
        if database is None:
            raise DataError(None, "vpr=model needs the test database (data root)")
        if not vpr.get("ckpt_path"):
            raise DataError(None, "vpr=model needs ckpt_path=<checkpoint> (or use vpr=oracle / vpr=simulated)")
        return ModelVPR(vpr["ckpt_path"], database, k=int(vpr.get("k", 25)),
                        image_size=vpr.get("image_size"), cache_dir=cache_dir,
                        batch_size=int(vpr.get("batch_size", 64)), device=str(vpr.get("device", "cpu")))
    if kind == "oracle":
        return OracleVPR(float(vpr.get("noise", 1.0)), float(vpr.get("spread", 3.0)), int(vpr.get("k", 25)), seed)
    if kind == "simulated":
        from src.localization.semireal import SimConfig

        if database is None:
            raise DataError(None, "vpr=simulated needs the database positions (data root)")
        sim = SimConfig(**{k: v for k, v in dict(vpr.get("sim") or {}).items() if k != "_target_"})
        return SimulatedVPR(sim, database.xy, seed)
    raise DataError(None, f"vpr.kind must be model | oracle | simulated, got {kind!r}")


def beacon_recall(beacons: Sequence[Beacon], candidates: Sequence[np.ndarray], radius: float = RECALL_RADIUS_M
                  ) -> dict[str, float]:
    """Rank-1 within ``radius`` of the truth: over all beacons and over the covered ones."""
    ok = np.array([np.linalg.norm(c[0] - b.xy) <= radius for b, c in zip(beacons, candidates)], dtype=bool)
    cov = np.array([b.covered for b in beacons], dtype=bool)
    return {"beacons": int(len(ok)), "covered": int(cov.sum()),
            "recall_all": float(ok.mean()) if len(ok) else math.nan,
            "recall_covered": float(ok[cov].mean()) if cov.any() else math.nan}
