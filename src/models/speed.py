"""CPU inference speed of the place models, the job of ``python -m src.bench [speed=quick]``.

``speed.models``: names of ``conf/backbone/*.yaml`` (the five of the paper by default; a new backbone's YAML
is one more name), ``<name>-fused`` for a backbone with ``fuse_dilations`` (MSGC). The aggregator on top is
the composed ``aggregator`` node (``+aggregator=gem``, any ``conf/aggregator/*.yaml``), else
``conf/aggregator/netvlad.yaml``.

Prints images/s for every model at 224x224 and 480x640, batch 1 and 8, NCHW and
channels_last, fp32 and bf16 autocast, with ``speed.threads`` (default 2) intra-op threads
(``conf/speed/full.yaml``; ``speed=quick``: 224x224, batch 1, fp32, 5 rounds of 0.25 s).

Fair measurement on a shared machine: models and settings are timed *interleaved*
(``speed.repeats`` rounds; each round visits every setting and every model for about
``speed.min_time`` seconds) after a warm-up; the reported figure uses the best (minimum) single-forward time over all rounds — the least
disturbed one — and the median is printed next to it. The load average before and after is
printed so that a disturbed run can be recognised.
Random weights (speed does not depend on them); ``torch.inference_mode``.

``msgc-fused`` is MSGC-Net with the parallel dilated branches folded into one identical
convolution (:meth:`src.models.backbones.msgc.MSGCModule.fuse_dilations`); same outputs, different
kernel shapes.
"""
from __future__ import annotations

import contextlib
import itertools
import os
import statistics
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import torch
import torch.nn as nn

MODEL_NAMES = ("vgg16", "alexnet", "mobilenetv3", "ghostnet", "msgc", "msgc-fused")  # the paper's (the default)
_CONF = Path(__file__).resolve().parents[2] / "conf"


def backbone_names() -> list[str]:
    """The backbones of this checkout: every ``conf/backbone/*.yaml`` (a new backbone's YAML included)."""
    return sorted(f.stem for f in (_CONF / "backbone").glob("*.yaml"))


def model_names() -> list[str]:
    """What ``speed.models`` may name: :func:`backbone_names` plus ``<name>-fused`` of the paper's MSGC."""
    names = backbone_names()
    return names + [f"{n}-fused" for n in names if f"{n}-fused" in MODEL_NAMES]


def build_models(names: Sequence[str], aggregator: Mapping | None = None) -> dict[str, nn.Module]:
    """PlaceModels from the repository's backbone yamls (random weights, eval mode), topped with
    ``aggregator`` (a config with ``_target_``; None: ``conf/aggregator/netvlad.yaml``)."""
    from omegaconf import OmegaConf

    from src.models.place_model import build_place_model, without_weights

    agg = (OmegaConf.to_container(OmegaConf.load(_CONF / "aggregator" / "netvlad.yaml")) if aggregator is None
           else dict(aggregator))
    models: dict[str, nn.Module] = {}
    for name in names:
        base = name.removesuffix("-fused")
        bcfg = without_weights(OmegaConf.to_container(OmegaConf.load(_CONF / "backbone" / f"{base}.yaml")))
        m = build_place_model(bcfg, agg).eval()
        if name.endswith("-fused"):
            m.backbone.fuse_dilations()
        models[name] = m
    return models


def _time_iters(model: nn.Module, x: torch.Tensor, ctx, min_time: float) -> list[float]:
    """Per-iteration forward times (s), for at least ``min_time`` seconds (and >= 1 iteration)."""
    times: list[float] = []
    with ctx():
        start = time.perf_counter()
        while True:
            t0 = time.perf_counter()
            model(x)
            t1 = time.perf_counter()
            times.append(t1 - t0)
            if t1 - start >= min_time:
                break
    return times


def run_benchmark(names: Sequence[str], sizes: Sequence[tuple[int, int]], batches: Sequence[int],
                  formats: Sequence[str], dtypes: Sequence[str], threads: int = 2, repeats: int = 5,
                  min_time: float = 0.4, warmup: int = 2, verbose: bool = True,
                  aggregator: Mapping | None = None,
                  models: Mapping[str, nn.Module] | None = None) -> list[dict[str, Any]]:
    """Benchmark every setting; returns one record per (model, size, batch, format, dtype).

    Each of the ``repeats`` rounds visits every setting and, within it, every model, so a
    setting's timings are spread over the whole run (robust to minutes-long interference).
    ``sec_per_batch`` is the best (minimum) single-forward time over all rounds, the estimator
    least affected by other processes; ``median_sec_per_batch`` is reported next to it. ``aggregator``: the
    aggregator config on every backbone (None: NetVLAD, ``conf/aggregator/netvlad.yaml``); ``models``: the
    :func:`build_models` of ``names`` when the caller has built them.
    """
    torch.set_num_threads(threads)
    models = dict(models) if models is not None else build_models(names, aggregator)
    agg_name = type(next(iter(models.values())).aggregator).__name__ if models else None
    cells = list(itertools.product(sizes, batches, formats, dtypes))
    gen = torch.Generator().manual_seed(0)
    inputs = {(hw, b): torch.randn(b, 3, *hw, generator=gen) for hw, b in itertools.product(sizes, batches)}
    times: dict[tuple, list[float]] = {}
    with torch.inference_mode():
        for r in range(repeats):
            for hw, b, fmt, dt in cells:
                mf = torch.channels_last if fmt == "channels_last" else torch.contiguous_format
                x = inputs[(hw, b)].contiguous(memory_format=mf)
                ctx = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if dt == "bf16" else contextlib.nullcontext
                for n, m in models.items():
                    m.to(memory_format=mf)
                    if r == 0:
                        with ctx():
                            for _ in range(warmup):
                                m(x)
                    times.setdefault((hw, b, fmt, dt, n), []).extend(_time_iters(m, x, ctx, min_time))
            if verbose:
                print(f"round {r + 1}/{repeats} done (load average {os.getloadavg()[0]:.2f})", flush=True)
    results: list[dict[str, Any]] = []
    for (hw, b, fmt, dt, n), ts in times.items():
        best, med = min(ts), statistics.median(ts)
        results.append({"model": n, "aggregator": agg_name, "height": hw[0], "width": hw[1], "batch": b,
                        "format": fmt, "dtype": dt, "threads": threads, "sec_per_batch": best,
                        "median_sec_per_batch": med, "iterations": len(ts), "images_per_s": b / best,
                        "images_per_s_median": b / med})
    if verbose:
        for rec in results:
            print(f"{rec['model']:12s} {rec['height']}x{rec['width']} b{rec['batch']} {rec['format']:13s} "
                  f"{rec['dtype']:4s} {rec['images_per_s']:8.1f} img/s best ({1e3 * rec['sec_per_batch']:.1f} "
                  f"ms/batch; median {rec['images_per_s_median']:.1f} img/s, {rec['iterations']} it)")
    return results


def markdown(results: list[dict[str, Any]]) -> str:
    """One row per model, one column per setting."""
    settings = list(dict.fromkeys((r["height"], r["width"], r["batch"], r["format"], r["dtype"]) for r in results))
    names = list(dict.fromkeys(r["model"] for r in results))
    table = {(r["model"], (r["height"], r["width"], r["batch"], r["format"], r["dtype"])): r["images_per_s"]
             for r in results}
    hdr = "| model | " + " | ".join(f"{h}x{w} b{b} {'CL' if f == 'channels_last' else 'NCHW'} {d}"
                                     for h, w, b, f, d in settings) + " |"
    lines = [hdr, "|---|" + "---:|" * len(settings)]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(f"{table[(n, s)]:.1f}" for s in settings) + " |")
    return "\n".join(lines) + "\n"


def run_speed(cfg: Any) -> list[dict[str, Any]]:
    """Run from a (Hydra) config: ``speed`` (models, sizes, batches, formats, dtypes, threads, repeats,
    min_time), ``output`` (JSON of the records, or null) and the optional ``aggregator`` node
    (``+aggregator=<name>``, default NetVLAD); prints the table and MSGC vs MobileNetV3."""
    from omegaconf import ListConfig, OmegaConf

    from src.utils.errors import DataError
    from src.utils.validate import check_float, check_int, check_int_list, check_size, check_writable

    s = cfg.speed
    names: dict[str, list] = {}
    for key, allowed in (("models", tuple(model_names())), ("formats", ("nchw", "channels_last")),
                         ("dtypes", ("fp32", "bf16"))):
        v = s[key]
        # a plain string is a one-item list (speed.models=msgc), not its letters
        vals = [v] if isinstance(v, str) else list(v) if isinstance(v, (list, tuple, ListConfig)) else None
        if vals is None:
            raise DataError(None, f"speed.{key}={v!r}: expected a list of {', '.join(allowed)}")
        bad = [x for x in vals if x not in allowed] or ([] if vals else ["(empty)"])
        if bad:
            raise DataError(None, f"speed.{key}: {bad[0]!r} is not one of {', '.join(allowed)}")
        names[key] = vals
    if not isinstance(s.sizes, (list, tuple, ListConfig)) or not len(s.sizes):
        v = list(s.sizes) if isinstance(s.sizes, ListConfig) else s.sizes
        raise DataError(None, f"speed.sizes={v!r}: expected a non-empty list of [H, W]")
    sizes = [check_size(cfg, f"speed.sizes[{i}]") for i in range(len(s.sizes))]  # [H, W], both >= 32 px
    batches = check_int_list(cfg, "speed.batches", lo=1)
    for key in ("threads", "repeats"):
        check_int(cfg, f"speed.{key}", lo=1)
    check_float(cfg, "speed.min_time", lo=0.0)
    if cfg.get("output"):
        check_writable(cfg.output, "output")
    agg_node = cfg.get("aggregator")
    aggregator = None
    if agg_node is not None:
        aggregator = (OmegaConf.to_container(agg_node, resolve=True) if OmegaConf.is_config(agg_node)
                      else agg_node)
        if not isinstance(aggregator, Mapping) or "_target_" not in aggregator:
            raise DataError(None, "aggregator: expected an aggregator config with _target_ (+aggregator=<name> of "
                                  "conf/aggregator/)")
    try:
        models = build_models(names["models"], aggregator)
    except (ValueError, KeyError) as exc:  # a bad aggregator option (aggregator.num_clusters=0): one line
        if isinstance(exc, DataError):
            raise
        raise DataError(None, f"aggregator: {exc.args[0] if isinstance(exc, KeyError) and exc.args else exc}") \
            from None
    print(f"models: {', '.join(names['models'])}, each with the "
          f"{type(next(iter(models.values())).aggregator).__name__} aggregator", flush=True)
    load0 = os.getloadavg()
    res = run_benchmark(names["models"], sizes, batches, names["formats"], names["dtypes"],  # positional: warmup 2,
                        int(s.threads), int(s.repeats), float(s.min_time), 2, True, aggregator, models)  # verbose
    load1 = os.getloadavg()
    print(f"\nload average (1 min) before/after: {load0[0]:.2f} / {load1[0]:.2f} on {os.cpu_count()} CPUs; "
          f"torch {torch.__version__}, {int(s.threads)} threads")
    print(markdown(res), end="")
    ref = {(r["model"], r["format"]): r["images_per_s"] for r in res
           if r["batch"] == 1 and (r["height"], r["width"]) == (224, 224) and r["dtype"] == "fp32"}
    for fmt in ("nchw", "channels_last"):
        mb = ref.get(("mobilenetv3", fmt))
        for m in ("msgc", "msgc-fused"):
            if mb and (m, fmt) in ref:
                print(f"{m} vs mobilenetv3 at 224, batch 1, {fmt}, fp32: {ref[(m, fmt)]:.1f} vs {mb:.1f} img/s "
                      f"(x{ref[(m, fmt)] / mb:.2f})")
    if cfg.get("output"):
        from src.utils.io import atomic_write_json

        atomic_write_json(cfg.output, {"load_average": [load0[0], load1[0]], "results": res})
    return res
