"""Candidate lists drawn from the MEASURED retrievals of a trained model (semi-real ablation source).

:func:`measure_retrievals` runs a checkpoint on the city's test queries (the same images and
search as ``src.evaluate``) and keeps, per query, the offsets of its top-K retrieved database
positions from the query's true position. :class:`MeasuredCandidates` re-applies those offsets at
the observation points of a real recording (e.g. the IPIN surveyed points): real inertial errors
meet the network's real error distribution -- right places at their measured offsets, wrong places
where the network put them -- instead of hand-set probabilities. It is a drop-in ``candidates``
source of :func:`src.localization.semireal.run_semireal` (``callable(gt_points, sim, seed) ->
(observations, true_rank)``, observation points chosen exactly as the simulator chooses them).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from src.fusion.kalman import Observation

__all__ = ["MeasuredRetrievals", "measure_retrievals", "MeasuredCandidates", "run_measured", "row_names"]


@dataclass
class MeasuredRetrievals:
    """Per test query: top-K offsets (Q, K, 2) in metres (retrieved minus true position); ``path``: the file
    it was loaded from ("" when measured in this run; not saved)."""

    offsets: np.ndarray
    model: str = ""
    path: str = ""

    @property
    def recall_at_1(self) -> float:
        return float(np.mean(np.linalg.norm(self.offsets[:, 0], axis=1) <= 25.0))

    def save(self, path: str | Path) -> None:
        from src.utils.io import atomic_write_with

        def write(tmp: Path) -> None:
            with open(tmp, "wb") as fh:
                np.savez(fh, offsets=self.offsets, model=self.model)

        atomic_write_with(path, write)

    @classmethod
    def load(cls, path: str | Path) -> "MeasuredRetrievals":
        """A saved ``measured.npz``; anything else (not an .npz, no ``offsets``, offsets not a finite
        (Q, K, 2) array) -> :class:`DataError` naming the file."""
        import zipfile

        from src.utils.errors import DataError

        p = Path(path)
        what = "a measured.npz of an earlier candidates=measured run: offsets (Q, K, 2) in metres, model"
        try:
            d = np.load(p, allow_pickle=False)
            if not hasattr(d, "files"):
                raise DataError(p, "not an .npz archive (a single .npy array)", what)
            with d:
                if "offsets" not in d.files:
                    raise DataError(p, f"no 'offsets' array (has: {', '.join(d.files) or 'none'})", what)
                raw = np.asarray(d["offsets"])
                model = str(d["model"]) if "model" in d.files else ""
        except DataError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise DataError(p, f"not a readable .npz ({type(exc).__name__}: {exc})".splitlines()[0], what) from None
        if raw.dtype.kind not in "iuf":
            raise DataError(p, f"offsets are not numbers (dtype {raw.dtype})", what)
        off = raw.astype(np.float64)
        if off.ndim != 3 or off.shape[2] != 2 or off.shape[0] < 1 or off.shape[1] < 1:
            raise DataError(p, f"offsets have shape {off.shape}, not (queries >= 1, K >= 1, 2)", what)
        if not np.isfinite(off).all():
            raise DataError(p, f"offsets hold {int((~np.isfinite(off)).sum())} non-finite values (NaN/inf)", what)
        return cls(off, model, str(p))

    def check_k(self, k: int) -> None:
        """A :class:`DataError` naming the file when lists loaded from one are shorter than ``k`` (``sim.k``):
        they would silently cap every candidate list at their K."""
        from src.utils.errors import DataError

        have = int(self.offsets.shape[1])
        if self.path and have < int(k):
            raise DataError(self.path, f"measured_retrievals hold top-{have} lists, fewer than sim.k={int(k)}; "
                                       f"measure longer ones (candidates=measured ckpt_path=CKPT sim.k={int(k)}, "
                                       f"without measured_retrievals=) or pass sim.k={have}")


def measure_retrievals(ckpt_path: str | Path, data_root: str | Path, k: int = 25, image_size=(120, 160),
                       cache_dir: str | Path | None = None, max_queries: int | None = None,
                       split: str = "test", database: Any = None) -> MeasuredRetrievals:
    """Top-K offsets of ``ckpt_path`` on the ``split`` queries of the synthetic city at ``data_root``
    (searched in the same split's database; ``database``: that database if already loaded)."""
    from src.data.images import load_image
    from src.data.sources import load_pitts
    from src.data.synthetic import UTM_OFFSET
    from src.localization.observer import ModelVPR, load_database

    root = Path(data_root)
    db = database if database is not None else load_database(root, split)
    src = load_pitts(root / "datasets" / f"synthetic_{split}.mat", root)
    q_xy = src.utm_q - np.asarray(UTM_OFFSET)
    n = len(src.q_paths) if max_queries is None else min(int(max_queries), len(src.q_paths))
    vpr = ModelVPR(ckpt_path, db, k=k, image_size=image_size, cache_dir=cache_dir)
    images = [np.array(load_image(p).convert("RGB")) for p in src.q_paths[:n]]
    idx = vpr.search(vpr.describe(images))
    return MeasuredRetrievals(db.xy[idx] - q_xy[:n, None, :], model=str(ckpt_path))


class MeasuredCandidates:
    """``candidates`` source of :func:`src.localization.semireal.run_semireal` from measured retrievals.

    At each observation point ``g`` a test query is drawn at random (seeded) and its top-K list is
    ``g + offsets``; the true rank is the first candidate within ``radius`` (25 m) of ``g``.
    """

    def __init__(self, measured: MeasuredRetrievals, radius: float = 25.0):
        self._check_k = getattr(measured, "check_k", None)
        self.offsets = np.asarray(measured.offsets, dtype=np.float64)
        self.radius = float(radius)

    def __call__(self, gt_points: np.ndarray, sim: Any, seed: int) -> tuple[list[Observation], np.ndarray]:
        from src.localization.semireal import _split

        if self._check_k is not None:   # saved lists shorter than sim.k: an error, not a silent cap
            self._check_k(int(sim.k))
        gt = np.asarray(gt_points, dtype=np.float64)
        obs_idx, _ = _split(len(gt), sim)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 2323]))
        out, ranks = [], []
        k = min(int(sim.k), self.offsets.shape[1])
        for j in obs_idx:
            off = self.offsets[int(rng.integers(len(self.offsets))), :k]
            out.append(Observation(gt[j, 1:3] + off, t=float(gt[j, 0])))
            ok = np.flatnonzero(np.linalg.norm(off, axis=1) <= self.radius)
            ranks.append(int(ok[0]) if len(ok) else -1)
        return out, np.asarray(ranks, dtype=np.int64)


_NAME_SEPARATORS = "_-/."


def row_names(names: Sequence[str]) -> tuple[str, list[str]]:
    """``(prefix, rows)``: the table rows of logs ``names`` without their common prefix, cut only where that
    prefix ends at a separator (``_ - / .``: ``T1`` / ``T10`` stay whole, ``X_rep01`` / ``X_rep02`` become
    ``rep01`` / ``rep02`` with ``prefix`` ``X_``, named in the table's header). Nothing is cut ("" and the names)
    for a single log or where a row would be empty or two rows alike."""
    names = [str(n) for n in names]
    common = os.path.commonprefix(names) if len(names) > 1 else ""
    cut = max((i + 1 for i, c in enumerate(common) if c in _NAME_SEPARATORS), default=0)
    rows = [n[cut:] for n in names]
    if not cut or not all(rows) or len(set(rows)) < len(rows):
        return "", names
    return names[0][:cut], rows


def run_measured(cfg: Any) -> dict[str, Any]:
    """``python -m src.localize recording=IMU candidates=measured ckpt_path=CKPT``: the semi-real ablation
    with the candidate lists drawn from ``ckpt_path``'s measured retrievals on the city's test queries.

    ``recording`` is one log or a folder of logs with ground-truth points (each read with the reader options
    ``allow_gaps`` / ``max_gap_s`` / ``units`` / ``acc_unit`` ... of :func:`src.imu.loader.reader_kwargs`, run
    through PDR with and without MDR, then :func:`src.localization.semireal.run_semireal` over ``seeds``). The
    retrievals are measured once (``measured.npz`` in the output folder; ``measured_retrievals=PATH`` reuses a
    saved one). ``ext_base`` and ``compare_white`` as in the simulated-candidates mode; a folder's logs are named
    as there (:func:`src.localization.semireal.log_names`). Prints one table (methods x logs, p75 mean over
    seeds, and the mean over the logs) and writes ``measured.json``.
    """
    from src.localization.fix_noise import vpr_image_size
    from omegaconf import OmegaConf

    from src.localization.semireal import check_split, find_recordings, log_names, run_semireal
    from src.imu.loader import load_recording, reader_kwargs
    from src.localization.cli import _build, _check_options, ensure_city, flag
    from src.pdr.pipeline import PDRConfig, run_pdr_pair
    from src.utils.errors import DataError
    from src.utils.io import atomic_write_json

    _check_options(cfg)   # seeds (and p, ps, ext_base) as in the simulated-candidates mode
    compare_white = flag(cfg, "compare_white")
    reader = reader_kwargs(cfg)   # allow_gaps, max_gap_s, units: checked before the retrievals are measured
    rec_path = Path(str(cfg.recording))
    if not rec_path.exists():
        raise DataError(rec_path, "recording not found")
    from src.utils.validate import check_output_dir

    out = check_output_dir(cfg)
    saved = cfg.get("measured_retrievals")
    vpr = OmegaConf.to_container(cfg.vpr, resolve=True)
    if saved:
        if not Path(str(saved)).is_file():
            raise DataError(saved, "measured_retrievals: file not found (a measured.npz of an earlier run)")
        measured = MeasuredRetrievals.load(str(saved))
    else:
        if not cfg.get("ckpt_path"):
            raise DataError(None, "candidates=measured needs ckpt_path=<checkpoint> (or measured_retrievals=PATH)")
        ensure_city(cfg.data)
        measured = measure_retrievals(str(cfg.ckpt_path), str(cfg.data.root), k=int(cfg.sim.k),
                                      image_size=vpr_image_size(vpr),
                                      cache_dir=Path(str(cfg.paths.cache_dir)) / "localize_db")
        measured.save(out / "measured.npz")
    sim = _build(cfg, "sim")
    measured.check_k(int(sim.k))   # before any PDR work
    fusion = _build(cfg, "fusion")
    from src.localization.fix_noise import apply_fix_std, extended_rows_fusion, resolve_fix_std

    std, note = resolve_fix_std(cfg.get("fix_std"), "measured", offsets=measured.offsets)
    ext_fusion = extended_rows_fusion(fusion, std)
    fusion = apply_fix_std(fusion, std)
    print(note)
    pdr = {k: v for k, v in (OmegaConf.to_container(cfg.pdr, resolve=True) or {}).items() if k != "_target_"}
    base = PDRConfig(**pdr)
    from src.localization.methods import note_both_tracks

    note_both_tracks(base)   # use_mdr=false: both tracks run anyway (one line on stderr)
    files = find_recordings(rec_path) if rec_path.is_dir() else [rec_path]
    if not files:
        raise DataError(rec_path, "no IMU logs (*.txt / *.csv, plain or compressed) in this folder")
    names = log_names(rec_path, files) if rec_path.is_dir() else [None]   # a single log: its recording's name
    ext_base = str(cfg.get("ext_base", "MDR-PDR"))
    source, seeds = MeasuredCandidates(measured), list(range(int(cfg.seeds)))
    logs: dict[str, dict[str, float]] = {}
    rank1 = []
    for f, name in zip(files, names):
        rec = load_recording(f, **reader)
        if rec.gt_points is None or len(rec.gt_points) < 3:
            raise DataError(f, "no ground-truth points (need >= 3 for the semi-real ablation)")
        check_split(f, len(rec.gt_points), sim)
        pdrs = run_pdr_pair(rec, base)
        res = run_semireal(pdrs, np.asarray(rec.gt_points, dtype=np.float64), sim, fusion, seeds,
                           compare_white=compare_white, ext_base=ext_base,
                           candidates=source, ext_fusion=ext_fusion)
        logs[name or rec.name] = {m: v["p75_mean"] for m, v in res["methods"].items()}
        rank1.append(res["rank1_correct_rate"])
    names = list(next(iter(logs.values())))
    mean = {m: float(np.mean([v[m] for v in logs.values()])) for m in names}
    prefix, short = row_names(list(logs))
    rows = [f"| log{f' ({prefix}…)' if prefix else ''} | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    rows += [f"| {r} | " + " | ".join(f"{v[m]:.2f}" for m in names) + " |" for r, v in zip(short, logs.values())]
    if len(logs) > 1:
        rows.append(f"| **mean of {len(logs)}** | " + " | ".join(f"**{mean[m]:.2f}**" for m in names) + " |")
    table = "\n".join(rows)
    rep = {"recording": str(rec_path), "model": measured.model, "recall_at_1_25m": measured.recall_at_1,
           "rank1_right_rate": float(np.mean(rank1)), "seeds": seeds, "logs": logs, "mean": mean, "table": table,
           "methods": {m: {"p75_mean": v} for m, v in mean.items()}, "fix_std": fusion.obs_std, "fix_std_note": note}
    atomic_write_json(out / "measured.json", rep)
    print(f"# Semi-real ablation with measured retrievals of {measured.model or 'a saved list'} "
          f"(R@1 within 25 m on the city's test queries {100 * measured.recall_at_1:.1f} %; rank 1 right in "
          f"{100 * rep['rank1_right_rate']:.0f} % of the lists drawn); p75 (m) at held-out points, mean over "
          f"{len(seeds)} seeds")
    print(table)
    print(f"json: {out / 'measured.json'}")
    return rep
