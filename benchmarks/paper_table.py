"""The paper's comparison table from a five-backbone multirun, plus a recall-vs-cost figure.

    .venv/bin/python -m src.train -m experiment=paper_synthetic backbone=msgc,alexnet,mobilenetv3,ghostnet,vgg16
    .venv/bin/python benchmarks/paper_table.py logs/paper_synthetic/multiruns/<timestamp>
    .venv/bin/python benchmarks/paper_table.py <sweep dir> --pitts-root /data/pitts --tokyo-root /data/tokyo247

For every job of the sweep (its job folders' ``metrics.json``, so a sweep stopped before its last job
still gives the rows it finished; every job ``multirun.yaml`` lists that has no folder, no
``metrics.json`` or no best checkpoint is named on stderr and in a "missing / failed jobs" line of
the table and ``missing_jobs`` of the JSON): the best checkpoint's test Recall@1/5/10/20/25
on the job's own synthetic city, overall and by condition (day / sunset / night) -- the job's own
test figures (``metrics.json``), or the checkpoint evaluated again with ``--reevaluate`` --, the
paper's Table 1 figures (thop MACs at 224x224, parameters without the NetVLAD centroids), CPU
images/s (batch 1, the training image size, ``--threads`` threads, best of a few runs), the budget
each job had (pretraining epochs and the scene val top-1 of its best epoch -- the checkpoint fine-tuning
started from --, fine-tuning steps and image size, the first
and last logged training loss, wall time) and the paper's place beside ours. The header names the
date, the machine (CPU model name) and the thread count. With ``--pitts-root`` / ``--tokyo-root``
the same checkpoints are also evaluated on the real Pitts30k-test / Tokyo 24/7 layouts (skipped with
a message when the folder is absent; a job whose evaluation fails is warned about and named in a note
under that table). Writes ``paper_table.md``, ``paper_table.json`` (``rows``,
``missing_jobs``) and ``recall_vs_cost.png`` into the sweep dir, or ``--output DIR`` (``--figure``
writes the figure elsewhere too, in its suffix's format). A moved or copied sweep reads its own
checkpoints (the recorded paths are rebased onto the job folders found); the synthetic city is the
one each job recorded (``data_root`` of its ``metrics.json``), wherever this runs.

Rows are named from the backbone and the aggregator the checkpoint holds (each JSON row's ``backbone`` and
``aggregator``, the class name): the paper's five backbones with NetVLAD keep the paper's names
(``MSGC-NetVLAD``), any other model is ``<backbone>-<aggregator>`` (``MSGC-GeM``, ``tinycnn-NetVLAD``). The
paper's place is given only to the paper's configurations (its backbones with NetVLAD); another aggregator on
a paper backbone has none (``-``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from src.models.complexity import aggregator_name, display_name  # noqa: E402 - after the path

PAPER_AGGREGATOR = "NetVLAD"  # the paper's aggregator: its figures and places are for <backbone>-NetVLAD
NS = (1, 5, 10, 20, 25)
CONDS = ("day", "sunset", "night")
# The paper's ranking (Tables 2-3, as issue 14 states it; the paper's recall figures are not in this
# repository, so none is quoted): MSGC-NetVLAD close to VGG16-NetVLAD, ahead of the other three
# (their order among themselves is not stated).
PAPER_PLACE = {"vgg16": "1", "msgc": "2 (close to VGG16)", "mobilenetv3": "3-5", "ghostnet": "3-5",
               "alexnet": "3-5"}
PAPER_RANKING = ("paper (Tables 2-3, Pitts30k and Tokyo 24/7): MSGC-NetVLAD close to VGG16-NetVLAD's recall "
                 "and ahead of MobileNetV3-, GhostNet- and AlexNet-NetVLAD (their order not stated here)")


def label(r: dict[str, Any]) -> str:
    """A row's model name: the paper's for its backbones with NetVLAD (``MSGC-NetVLAD``), else ``<backbone>-
    <aggregator>`` (``MSGC-GeM``, ``tinycnn-NetVLAD``); a row that records no aggregator (a JSON written before
    the rows had one): the backbone's paper name, or the backbone itself."""
    return display_name(str(r["backbone"]), r.get("aggregator"))   # a paper backbone with NetVLAD: its DISPLAY name


def is_paper_config(r: dict[str, Any]) -> bool:
    """The row is one of the paper's models (a backbone of its Table 1 with NetVLAD): it has a paper's place."""
    return str(r["backbone"]) in PAPER_PLACE and r.get("aggregator", PAPER_AGGREGATOR) == PAPER_AGGREGATOR


def paper_place(r: dict[str, Any]) -> str:
    """The paper's place of the row's model (:data:`PAPER_PLACE`), ``-`` for a model the paper has not."""
    return PAPER_PLACE[str(r["backbone"])] if is_paper_config(r) else "-"


def cpu_model() -> str:
    """The CPU's model name (what ``lscpu`` prints as ``Model name``)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


def _num(v) -> float:
    """A figure of metrics.json: null (a NaN / infinite value, written as strict JSON) is NaN."""
    return float("nan") if v is None else float(v)


def job_test_figures(metrics: dict[str, Any]) -> dict[str, Any] | None:
    """The job's own test figures (``test/R@N``, ``test/<condition>/R@N``) in :func:`evaluate`'s shape."""
    if not all(f"test/R@{n}" in metrics for n in NS):
        return None
    rec = {f"R@{n}": _num(metrics[f"test/R@{n}"]) for n in NS}
    bc = {c: {f"R@{n}": _num(metrics[f"test/{c}/R@{n}"]) for n in NS if f"test/{c}/R@{n}" in metrics}
          for c in CONDS}
    return {"recall": rec, "by_condition": {c: v for c, v in bc.items() if v} or None, "source": "metrics.json"}


def loss_curve(out_dir: Path, tag: str = "train/loss_epoch") -> list[float]:
    """The job's logged training loss per epoch (TensorBoard events of the fine-tuning run)."""
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        return []
    vals: list[tuple[int, float]] = []
    for ev in sorted((out_dir / "tensorboard").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(ev), size_guidance={"scalars": 0})
        acc.Reload()
        if tag in acc.Tags().get("scalars", []):
            vals += [(e.step, float(e.value)) for e in acc.Scalars(tag)]
    return [v for _, v in sorted(vals)]


def _is_sweep(d: Path) -> bool:
    # a job folder (its own .hydra/) is none: its pretrain/metrics.json is no job of a sweep
    return ((d / "combined.json").is_file() or (d / "multirun.yaml").is_file()
            or (not (d / ".hydra").is_dir() and any(d.glob("*/metrics.json"))))


def resolve_sweep(path: Path) -> Path:
    """``path`` itself when it is a multirun directory, else its latest multirun (``.../multiruns``)."""
    from src.utils.errors import DataError

    if path.is_dir() and _is_sweep(path):
        return path
    if (path / ".hydra").is_dir() and (path / "metrics.json").is_file():
        raise DataError(path, "this is a job folder; pass its parent (the sweep)")
    subs = sorted(d for d in path.iterdir() if d.is_dir() and _is_sweep(d)) if path.is_dir() else []
    if not subs:
        raise DataError(path, "no combined.json and no <job>/metrics.json here or in a sub-folder",
                        "a src.train multirun directory (or the multiruns/ folder above it)")
    print(f"[paper_table] latest sweep under {path}: {subs[-1].name}")
    return subs[-1]


def expected_jobs(sweep: Path) -> list[list[str]] | None:
    """The jobs ``multirun.yaml`` launches, each as its override list (Hydra's basic sweeper: the product
    of the sweep overrides, in job order); None when the sweep does not say (no ``multirun.yaml``,
    another sweeper)."""
    f = sweep / "multirun.yaml"
    if not f.is_file():
        return None
    try:
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
        from hydra.core.override_parser.overrides_parser import OverridesParser
        from omegaconf import OmegaConf

        h = OmegaConf.to_container(OmegaConf.load(f).hydra, resolve=False)
        if not str((h.get("sweeper") or {}).get("_target_", "")).endswith("BasicSweeper"):
            return None
        params = [f"{k}={v}" for k, v in ((h["sweeper"].get("params") or {}).items())]
        overrides = OverridesParser.create().parse_overrides(params + list(h["overrides"]["task"]))
        return [list(j) for j in BasicSweeper.split_arguments(overrides, None)[0]]
    except Exception as e:  # noqa: BLE001 - the table still names what it finds
        print(f"[warn] {f}: the sweep's job list could not be read ({type(e).__name__}: {e}); "
              "jobs that left no folder are not named", file=sys.stderr)
        return None


def _job_num_of(job_dir: Path) -> int | None:
    """Hydra's ``hydra.job.num`` of a job folder (``.hydra/hydra.yaml``)."""
    from omegaconf import OmegaConf

    try:
        h = OmegaConf.to_container(OmegaConf.load(job_dir / ".hydra" / "hydra.yaml"), resolve=False)
        return int(h["hydra"]["job"]["num"])
    except Exception:  # noqa: BLE001
        return None


def jobs_of(sweep: Path) -> tuple[list[tuple[Path, dict[str, Any]]], list[str]]:
    """``(job folder, metrics.json)`` of every job with a best checkpoint, in job order, and one line per
    job that has none: no folder (``multirun.yaml`` lists it), no ``metrics.json`` (failed, interrupted or
    still running), an unreadable one, or no best checkpoint. Each missing job is warned about on stderr."""
    from src.utils.errors import DataError
    from src.utils.hydra_callbacks import job_dirs

    rows: list[tuple[Path, dict[str, Any]]] = []
    missing: list[str] = []
    dirs = [d for d in job_dirs(sweep) if (d / ".hydra").is_dir() or (d / "metrics.json").is_file()]
    expected = expected_jobs(sweep)
    if expected is not None:
        nums = {_job_num_of(d) for d in dirs}
        swept = [k for k in dict.fromkeys(o.split("=", 1)[0] for j in expected for o in j)
                 if len({o for j in expected for o in j if o.split("=", 1)[0] == k}) > 1]
        for i, job in enumerate(expected):
            if i not in nums:
                what = " ".join(o for o in job if o.split("=", 1)[0] in swept)
                missing.append(f"job #{i}{f' ({what})' if what else ''}: no job folder (failed before it started, "
                               "or not launched yet)")
    if not dirs and (sweep / "combined.json").is_file():  # the table needs each job's .hydra/config.yaml
        raise DataError(sweep, "job folders missing; combined.json alone cannot rebuild the table")
    for d in dirs:
        rel = d.relative_to(sweep).as_posix()
        m = d / "metrics.json"
        if not m.is_file():
            missing.append(f"{rel}: no metrics.json (failed, interrupted or still running)")
            continue
        try:
            r = json.loads(m.read_text())
        except (OSError, json.JSONDecodeError) as e:
            missing.append(f"{rel}: metrics.json unreadable ({e})")
            continue
        if not isinstance(r, dict) or not r.get("best_checkpoint"):
            missing.append(f"{rel}: no best checkpoint in metrics.json")
            continue
        r["job"] = rel
        rows.append((d, r))
    for line in missing:
        print(f"[warn] {sweep}: {line}; left out of the table", file=sys.stderr)
    if not rows:
        raise DataError(sweep, "no job with a best checkpoint" + (f" ({'; '.join(missing)})" if missing else ""),
                        "a src.train multirun directory of fine-tuning jobs")
    return rows, missing


def job_file(path: str | None, job: dict[str, Any], job_dir: Path, what: str, required: bool = True) -> Path | None:
    """A file a job recorded (absolute, under its ``output_dir``), in the job folder found: a sweep that was
    moved or copied has its files beside this table, not at the recorded place (a copy must not read the
    original's). A missing file is an error naming the job (``required``), else None."""
    from src.utils.errors import DataError

    if not path:
        return None
    p = Path(path)
    rec = job.get("output_dir")
    if rec and Path(rec).resolve() != job_dir.resolve():
        try:
            p = job_dir / p.relative_to(rec)
        except ValueError:
            pass  # recorded outside the job's folder: read where recorded
    if not p.is_file():
        if not required:
            return None
        moved = f" (recorded as {path})" if str(p) != str(path) else ""
        raise DataError(p, f"job {job.get('job')}: its {what} is missing{moved}",
                        "the sweep's job folders as src.train wrote them, checkpoints included")
    return p


def _load_ckpt(path: Path) -> dict[str, Any] | None:
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)  # the project's checkpoints load so
    except Exception:  # noqa: BLE001 - unreadable: the caller takes the next source
        return None
    return ck if isinstance(ck, dict) else None


def pretrain_top1(job: dict[str, Any], job_dir: Path) -> tuple[float | None, str]:
    """The pretraining stage's scene val top-1 of the checkpoint fine-tuning started from (its best) and
    where it comes from (``"best epoch"`` or ``"last epoch"``).

    ``metrics.json``'s ``pretrain.best_model_score`` (recorded since it exists); for sweeps written
    before, the stage's ModelCheckpoint state: the best checkpoint holds weights only, so its
    ``last.ckpt`` -- written at each epoch end just before ModelCheckpoint's own update, so its state
    is the previous epoch's: when it names the best checkpoint, its score is the best's; when the
    best checkpoint is of the last epoch itself, the last epoch's ``val/top1`` is the best's. Else the
    last epoch's ``val/top1``, said so.
    """
    pre = job.get("pretrain") or {}
    score = pre.get("best_model_score")
    if pre.get("monitor") == "val/top1" and isinstance(score, (int, float)):
        return float(score), "best epoch"
    last = (pre.get("metrics") or {}).get("val/top1")
    last = float(last) if isinstance(last, (int, float)) else None
    best = job_file(pre.get("best_checkpoint"), job, job_dir, "pretraining best checkpoint", required=False)
    best_ck = _load_ckpt(best) if best is not None else None
    if best_ck is not None:
        for c in (best, best.parent / "last.ckpt"):
            ck = best_ck if c == best else (_load_ckpt(c) if c.is_file() else None)
            if ck is None:
                continue
            for key, v in (ck.get("callbacks") or {}).items():
                if (str(key).startswith("ModelCheckpoint") and isinstance(v, dict) and v.get("monitor") == "val/top1"
                        and v.get("best_model_score") is not None
                        and Path(str(v.get("best_model_path", ""))).name == best.name):
                    return float(v["best_model_score"]), "best epoch"
            if (c != best and last is not None and ck.get("epoch") is not None
                    and ck.get("epoch") == best_ck.get("epoch") and ck.get("global_step") == best_ck.get("global_step")):
                return last, "best epoch"  # the best checkpoint is the last epoch's
    return (last, "last epoch") if last is not None else (None, "-")


def descriptors(model, paths: Sequence[str], size, batch: int = 64) -> np.ndarray:
    from torch.utils.data import DataLoader

    from src.data.images import ImageListDataset, collate_skip_none, make_transform

    ds = ImageListDataset(list(paths), make_transform(size))
    out = []
    with torch.inference_mode():
        for x, _ in DataLoader(ds, batch_size=batch, collate_fn=collate_skip_none):
            out.append(model(x).float())
    return torch.cat(out).numpy()


def evaluate(model, source, size) -> dict[str, Any]:
    from src.retrieval.evaluation import evaluate_descriptors

    d = descriptors(model, source.db_paths + source.q_paths, size)
    n = len(source.db_paths)
    r = evaluate_descriptors(d[n:], d[:n], source, ns=NS)
    return {"recall": r["recall"], "by_condition": r["recall_by_condition"], "num_queries": r["num_queries"]}


def images_per_s(model, size, repeats: int = 20) -> float:
    x = torch.randn(1, 3, *size)
    with torch.inference_mode():
        for _ in range(3):
            model(x)
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            model(x)
            best = min(best, time.perf_counter() - t0)
    return 1.0 / best


def chance_recall(source, ns: Sequence[int] = NS) -> dict[str, float]:
    """Expected Recall@N of a random ranking: ``1 - C(N - p, n) / C(N, n)`` per query with ``p`` of the
    ``N`` database images within the positives radius, averaged over all the queries (one without a
    positive counts 0, a miss, as in Recall@N)."""
    from src.data.ground_truth import positives_within

    pos = positives_within(source.utm_db, source.utm_q, float(source.pos_dist_thr), sort=False)
    p = np.array([len(x) for x in pos], dtype=np.float64)  # p = 0: never a hit (miss stays 1)
    n_db = len(source.utm_db)
    out = {}
    for n in ns:
        miss = np.ones_like(p)
        for i in range(n):
            miss *= np.clip((n_db - p - i) / (n_db - i), 0.0, 1.0)
        out[f"R@{n}"] = float(100.0 * (1.0 - miss).mean()) if len(p) else 0.0
    return out


def synthetic_test_source(job_cfg) -> Any:
    from hydra.utils import instantiate

    return instantiate(job_cfg.data.splits.test)


def real_eval(ckpt: str, key: str, root: str | None, out: Path, job: str = "") -> dict[str, Any] | None:
    """``python -m src.evaluate`` (the real protocol: Tokyo NMS, query resizing) on a real layout; None when
    skipped (no ``root``, its ``.mat`` absent), ``{"failed": reason}`` when the evaluation stopped (its error
    is on stderr; warned about, the table goes on)."""
    import subprocess

    from src.utils.overrides import hydra_quote as _q

    if not root:
        return None
    mat = {"pitts30k": "pitts30k_test.mat", "tokyo247": "tokyo247.mat"}[key]
    if not Path(root, "datasets", mat).is_file():
        print(f"[skip] {key}: {Path(root, 'datasets', mat)} not found")
        return None
    # absolute paths: the evaluation runs in the repository (cwd=ROOT), this script anywhere
    ckpt, root, out = (os.path.abspath(v) for v in (ckpt, root, out))
    cmd = [sys.executable, "-m", "src.evaluate", f"ckpt_path={_q(ckpt)}", f"data={key}", f"data.root={_q(root)}",
           f"output={_q(out)}", "image_size=[480,640]"] + (["query_resize=640"] if key == "tokyo247" else [])
    # its Hydra run folder beside the JSON (by default it went into the repository's logs/eval/runs/)
    cmd.append(f"hydra.run.dir={_q(str(Path(out).parent / 'eval_runs' / Path(out).stem))}")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    rc = subprocess.run(cmd, cwd=ROOT).returncode
    if rc != 0:
        why = f"python -m src.evaluate stopped (exit {rc}; its error above)"
        print(f"[warn] {f'job {job}: ' if job else ''}{key} evaluation of {ckpt} failed: {why}; left out of the {key} table",
              file=sys.stderr)
        return {"failed": why}
    out = Path(out)
    r = json.loads(out.read_text())
    return {"recall": r["recall"], "by_condition": r.get("recall_by_condition"), "num_queries": r.get("num_queries")}


def build_table(sweep: Path, pitts_root: str | None = None, tokyo_root: str | None = None,
                speed: bool = True, threads: int = 1, reevaluate: bool = False,
                out: Path | None = None) -> tuple[list[dict[str, Any]], list[str]]:
    """The rows of the jobs with a best checkpoint and the lines naming the jobs left out
    (:func:`jobs_of`); ``out``: where the real evaluations' JSON go (default: the sweep dir)."""
    from omegaconf import OmegaConf

    from src.models.complexity import model_complexity
    from src.models.place_model import load_place_model

    torch.set_num_threads(threads)
    out = Path(out) if out is not None else sweep
    rows = []
    jobs, missing = jobs_of(sweep)
    for out_dir, job in jobs:
        cfg = OmegaConf.load(out_dir / ".hydra" / "config.yaml")
        OmegaConf.update(cfg, "paths.output_dir", str(out_dir), force_add=True)
        if job.get("data_root"):  # the city the job used (the config's root may depend on its cwd)
            OmegaConf.update(cfg, "data.root", str(job["data_root"]), force_add=True)
        else:
            print(f"[warn] job {job['job']}: metrics.json records no data_root; its city is the config's "
                  f"data.root resolved here (cwd {os.getcwd()})", file=sys.stderr)
        size = tuple(int(v) for v in cfg.task.image_size)
        ckpt = str(job_file(job["best_checkpoint"], job, out_dir, "best checkpoint"))
        model = load_place_model(ckpt)
        name = str(job.get("backbone") or cfg.backbone.get("name") or
                   str(cfg.backbone.get("_target_", "backbone")).rsplit(".", 1)[-1])
        aggregator = aggregator_name(model.aggregator)  # the class the checkpoint holds: NetVLAD, GeM, ...
        pre = job.get("pretrain") or {}
        ps = cfg.get("pretrain_stage") or {}
        row: dict[str, Any] = {"job": job["job"], "backbone": name, "aggregator": aggregator,
                               "image_size": list(size),
                               "global_step": job.get("global_step"), "epochs": int(cfg.trainer.max_epochs),
                               "batch_queries": int(cfg.task.datamodule.batch_size),
                               "num_negs": int(cfg.task.datamodule.mining.num_negs),
                               "timings_s": job.get("timings_s"), "pretrain_timings_s": pre.get("timings_s"),
                               "pretrain_epochs": (ps.get("trainer") or {}).get("max_epochs") if pre else None,
                               "pretrain_image_size": list((ps.get("task") or {}).get("image_size") or []) or None,
                               "train_loss_per_epoch": loss_curve(out_dir)}
        if pre:
            row["pretrain_val_top1"], row["pretrain_val_top1_of"] = pretrain_top1(job, out_dir)
        own = None if reevaluate else job_test_figures(job.get("metrics") or {})
        test_src = synthetic_test_source(cfg)
        row["synthetic_test"] = own or evaluate(model, test_src, size)
        row["synthetic_test_chance"] = chance_recall(test_src)
        for key, root in (("pitts30k", pitts_root), ("tokyo247", tokyo_root)):
            res = real_eval(ckpt, key, root, out / f"{job['job'].replace('/', '_')}_{key}.json", job["job"])
            if res is not None:
                row[key] = res
        cx = model_complexity(load_place_model(ckpt), name)
        row["macs_224_M"], row["params_M"] = cx["macs_224"], cx["params_paper"]
        if speed:
            row["images_per_s"] = images_per_s(model, size)
        rows.append(row)
        print(f"{label(row)}: test R@1 {row['synthetic_test']['recall']['R@1']:.1f}", flush=True)
    return rows, missing


def header(rows: list[dict[str, Any]], sweep: Path, threads: int, missing: Sequence[str] = ()) -> str:
    """Date, machine, budget, the paper's ranking and the jobs left out: what the table was measured on."""
    import datetime

    r0 = rows[0] if rows else {}
    size = "x".join(str(v) for v in r0.get("image_size", []))
    psize = "x".join(str(v) for v in (r0.get("pretrain_image_size") or []))
    steps = sorted({r.get("global_step") for r in rows})
    budget = (f"fine-tuning {'/'.join(str(s) for s in steps)} steps of {r0.get('batch_queries')} queries x "
              f"(1 + 1 + {r0.get('num_negs')}) at {size} over {r0.get('epochs')} epoch(s)")
    if r0.get("pretrain_epochs"):
        budget = f"scene pretraining {r0['pretrain_epochs']} epochs at {psize}, then " + budget
    return "\n".join([
        f"Sweep `{sweep.name}`; table written {datetime.date.today().isoformat()} on {cpu_model()} "
        f"({os.cpu_count()} logical CPUs); img/s: batch 1 at {size}, {threads} thread(s).",
        f"Budget, the same for every job: {budget}.",
        f"Ranking here (test R@1; '=' the same R@1, then by R@5): {ranking(rows)}; "
        f"{PAPER_RANKING}.", *([not_paper_line(rows)] if not_paper_line(rows) else []),
        *([missing_line(missing)] if missing else []), ""])


def not_paper_line(rows: list[dict[str, Any]]) -> str:
    """A line naming the rows of a paper backbone with another aggregator (no paper's place: the paper's
    figures are for its backbones with NetVLAD), "" when none."""
    other = [label(r) for r in rows if str(r["backbone"]) in PAPER_PLACE and not is_paper_config(r)]
    if not other:
        return ""
    return (f"No paper's place for {', '.join(other)}: the paper ranks its backbones with {PAPER_AGGREGATOR} "
            f"only.")


def missing_line(missing: Sequence[str]) -> str:
    return f"**missing / failed jobs** (not in the table): {'; '.join(missing)}."


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _is_ranked(r: dict[str, Any], split: str) -> bool:
    """A job with an R@1 figure (``_num`` turns a metrics.json ``null``, a NaN / infinite value, into NaN)."""
    return _finite(r[split]["recall"]["R@1"])


def _key(r: dict[str, Any], split: str) -> tuple[bool, float, bool, float]:
    """Sort key: higher R@1 first, then higher R@5; a job without an R@1 (NaN) after every job with one, and a
    missing R@5 after a present one (a NaN compared nothing: such a job came first and shared no place)."""
    rec = r[split]["recall"]
    r1, r5 = rec["R@1"], rec["R@5"]
    return (not _finite(r1), -round(float(r1), 6) if _finite(r1) else 0.0,
            not _finite(r5), -round(float(r5), 6) if _finite(r5) else 0.0)


def _ranked(rows: list[dict[str, Any]], split: str = "synthetic_test") -> list[dict[str, Any]]:
    """By R@1, ties broken by R@5 (exact ties: by name, so that the job order does not matter); the jobs
    without an R@1 figure last."""
    return sorted(rows, key=lambda r: (_key(r, split), label(r)))


def places(rows: list[dict[str, Any]], split: str = "synthetic_test") -> list[str]:
    """Competition ranking of :func:`_ranked`'s rows: the same (R@1, R@5) the same place, marked ``=``
    (``1=``, ``1=``, ``3``); a job without an R@1 figure has no place (``-``)."""
    ranked = _ranked(rows, split)
    keys = [_key(r, split) for r in ranked if _is_ranked(r, split)]
    out = []
    for r in ranked:
        k = _key(r, split)
        out.append(f"{1 + sum(o < k for o in keys)}{'=' if keys.count(k) > 1 else ''}" if _is_ranked(r, split)
                   else "-")
    return out


def ranking(rows: list[dict[str, Any]], split: str = "synthetic_test") -> str:
    """``A > B = C`` by R@1 (``=``: the same R@1, the order then by R@5); the jobs without an R@1 figure are
    named after it as not ranked."""
    out = ""
    prev = None
    ranked = [r for r in _ranked(rows, split) if _is_ranked(r, split)]
    for r in ranked:
        r1 = r[split]["recall"]["R@1"]
        if prev is not None:
            out += " = " if abs(r1 - prev) < 1e-9 else " > "
        out += label(r)
        prev = r1
    unranked = [label(r) for r in _ranked(rows, split) if not _is_ranked(r, split)]
    if unranked:
        out += ("; " if ranked else "none; ") + f"not ranked (no R@1 figure): {', '.join(unranked)}"
    return out


def markdown(rows: list[dict[str, Any]], split: str = "synthetic_test") -> str:
    head = ("| Model | " + " | ".join(f"R@{n}" for n in NS) + " | " + " | ".join(f"{c} R@1/5" for c in CONDS)
            + " | Params (M) | MACs 224 (M) | img/s | place | paper's place | scene val top-1 (%, best epoch) "
              "| FT steps "
              "| loss first -> last epoch | wall (min) |")
    lines = [head, "|---|" + "---:|" * (len(NS) + len(CONDS) + 9)]
    for place, r in zip(places(rows, split), _ranked(rows, split)):
        rec, bc = r[split]["recall"], r[split].get("by_condition") or {}
        cells = [f"{rec[f'R@{n}']:.1f}" for n in NS]
        cells += [f"{bc[c]['R@1']:.1f}/{bc[c]['R@5']:.1f}" if c in bc else "-" for c in CONDS]
        ips = f"{r['images_per_s']:.0f}" if "images_per_s" in r else "-"
        cells += [f"{r['params_M']:.2f}", f"{r['macs_224_M']:.0f}", ips]
        cells += [place, paper_place(r)]
        top1 = r.get("pretrain_val_top1")
        of = "" if r.get("pretrain_val_top1_of") == "best epoch" else " (last epoch: no best score recorded)"
        cells.append(f"{100 * top1:.1f}{of}" if isinstance(top1, (int, float)) else "-")
        cells.append(str(r.get("global_step", "-")))
        loss = r.get("train_loss_per_epoch") or []
        cells.append(f"{loss[0]:.3f} -> {loss[-1]:.3f}" if loss else "-")
        wall = ((r.get("timings_s") or {}).get("total"))
        cells.append(f"{wall / 60:.1f}" if isinstance(wall, (int, float)) else "-")
        lines.append(f"| {label(r)} | " + " | ".join(cells) + " |")
    chance = rows[0].get(f"{split}_chance") if rows else None
    if chance:
        lines.append("| chance (random ranking) | " + " | ".join(f"{chance[f'R@{n}']:.1f}" for n in NS)
                     + " |" + " |" * (len(CONDS) + 9))
    return "\n".join(lines)


def real_tables(rows: list[dict[str, Any]]) -> str:
    """The Pitts30k / Tokyo 24/7 tables of the rows evaluated there, each with a note naming the jobs whose
    evaluation failed ("" when none was asked for)."""
    md = ""
    for key in ("pitts30k", "tokyo247"):
        done = [r for r in rows if "recall" in (r.get(key) or {})]
        failed = [r["job"] for r in rows if "failed" in (r.get(key) or {})]
        if done:
            md += f"\n\n{key}:\n" + markdown(done, key)
        if failed:
            md += (f"\n\n{key}: **evaluation failed** for {', '.join(failed)} (python -m src.evaluate stopped; "
                   "its error is on stderr), not in this table.")
    return md


def figure(rows: list[dict[str, Any]], path: Path, split: str = "synthetic_test") -> None:
    """R@1 and R@5 against MACs (log scale), marker size ~ parameters, the chance level dashed. A job whose
    figure is not a number (NaN R@N) cannot be drawn: the panel's title names it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8))
    chance = rows[0].get(f"{split}_chance") if rows else None
    for ax, n in zip(axes, (1, 5)):
        top = 0.0
        drawn = [r for r in rows if _finite(r[split]["recall"][f"R@{n}"]) and _finite(r["macs_224_M"])
                 and r["macs_224_M"] > 0]
        left_out = [label(r) for r in rows if not any(r is d for d in drawn)]
        if left_out:  # a NaN point is silently invisible; say which jobs are not in this panel
            ax.set_title(f"not drawn (no R@{n} / MACs figure): {', '.join(left_out)}", fontsize=8, color="tab:red")
        for i, r in enumerate(sorted(drawn, key=lambda r: r["macs_224_M"])):
            x, y = r["macs_224_M"], r[split]["recall"][f"R@{n}"]
            top = max(top, y)
            ax.scatter([x], [y], s=40 + 40 * r["params_M"], alpha=0.8)
            ax.annotate(label(r).removesuffix("-NetVLAD"), (x, y),
                        textcoords="offset points", xytext=(6, 8 if i % 2 == 0 else -12), fontsize=8)
        if chance:
            ax.axhline(chance[f"R@{n}"], ls="--", color="grey", lw=1, label="chance (random ranking)")
            ax.legend(fontsize=7, loc="lower right")
            top = max(top, chance[f"R@{n}"])  # the chance line inside the axes too
        ax.set_ylim(0, max(top * 1.25, 1.0))
        ax.set_xscale("log")
        ax.set_xlabel("MACs at 224x224 (M, log); marker size ~ params")
        ax.set_ylabel(f"R@{n} (%), {split.replace('_', ' ')}")
        ax.grid(alpha=0.3)
    from src.utils.io import atomic_path

    try:
        fig.tight_layout()
        with atomic_path(path) as tmp:  # the temporary keeps the suffix; the format is the suffix's
            fig.savefig(tmp, dpi=100, format=figure_format(path))
    finally:
        plt.close(fig)


def figure_format(path: Path) -> str:
    """The image format of ``path``'s suffix (``.svg``, ``.pdf``, ...; none: PNG); an unknown one is an error."""
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = Path(path).suffix[1:].lower() or "png"
    if fmt not in FigureCanvasBase.get_supported_filetypes():
        raise ValueError(f"{path}: unknown figure format {fmt!r} (one of: "
                         f"{', '.join(sorted(FigureCanvasBase.get_supported_filetypes()))})")
    return fmt


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep", type=Path)
    ap.add_argument("--pitts-root", default=None)
    ap.add_argument("--tokyo-root", default=None)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--threads", type=int, default=1, help="torch threads for img/s (default 1)")
    ap.add_argument("--reevaluate", action="store_true",
                    help="evaluate the best checkpoints on the test split again instead of reading metrics.json")
    ap.add_argument("--figure", type=Path, default=None,
                    help="also write the figure to this path (its suffix picks the format: .png, .svg, .pdf, ...)")
    ap.add_argument("--output", type=Path, default=None,
                    help="folder for paper_table.md/.json, recall_vs_cost.png and the real evaluations' JSON "
                         "(default: the sweep dir)")
    args = ap.parse_args(argv)
    if args.threads < 1:
        ap.error(f"--threads must be >= 1, got {args.threads}")
    from src.utils.io import atomic_write_json, atomic_write_text

    if args.figure is not None:
        try:
            figure_format(args.figure)
        except ValueError as e:
            ap.error(str(e))
    args.sweep = resolve_sweep(args.sweep)
    out = (args.output if args.output is not None else args.sweep).absolute()
    out.mkdir(parents=True, exist_ok=True)

    rows, missing = build_table(args.sweep, args.pitts_root, args.tokyo_root, speed=not args.no_speed,
                                threads=args.threads, reevaluate=args.reevaluate, out=out)
    md = header(rows, args.sweep, args.threads, missing) + markdown(rows)
    md += real_tables(rows)
    atomic_write_json(out / "paper_table.json", {"sweep": str(args.sweep.absolute()), "rows": rows,
                                                 "missing_jobs": list(missing)})
    atomic_write_text(out / "paper_table.md", md + "\n")
    figure(rows, out / "recall_vs_cost.png")
    if args.figure is not None:
        figure(rows, args.figure)
    print(md)
    print(f"wrote {out / 'paper_table.md'}, paper_table.json, recall_vs_cost.png")
    if missing:
        print(f"[warn] {len(missing)} job(s) of the sweep are not in the table: {missing_line(missing)}", file=sys.stderr)
    return rows


if __name__ == "__main__":
    from src.utils.runtime import cli_errors

    cli_errors(main)()
