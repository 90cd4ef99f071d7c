"""``python -m src.demo`` (``make demo``): the main job on the embedded default.

Generates the `small` synthetic city (cached after the first run), initialises MSGC-NetVLAD
(k-means), reports test-split Recall@N of the untrained model, trains it with the NetVLAD triplet
protocol, reports Recall@N of the trained model side by side, the time of each stage and where
the TensorBoard logs are. Any ``python -m src.train`` override works here too.

The last stage is the product's chain end to end (``python -m src.localize``): three ~1.5 km walks
through the city's test district with the trained MSGC-NetVLAD in the loop (PDR, MDR-PDR,
PDR-VPR without / with GES; mean ± std over walk seeds 0-2, ``+localize_walks=N`` for another
count); ``+localize_stage=false`` skips it.
"""
from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig

from src.training.pipeline import run as train
from src.utils.runtime import cli_errors


def report(result: dict, elapsed: float) -> str:
    ns = [k.split("/", 1)[1] for k in result["metrics"] if k.startswith("test/R@")]
    ns = sorted(set(ns), key=lambda s: int(s[2:]))
    head = "| MSGC-NetVLAD | " + " | ".join(ns) + " |"
    sep = "|---|" + "---|" * len(ns)
    rows = []
    table = [("untrained (random init, k-means NetVLAD)", result.get("untrained_metrics", {}))]
    if result.get("pretrained_metrics"):
        table.append(("after pretraining, before fine-tuning", result["pretrained_metrics"]))
    table.append(("trained" + (" (pretraining + fine-tuning)" if result.get("pretrain") else ""), result["metrics"]))
    for label, m in table:
        rows.append(f"| {label} | " + " | ".join(f"{m.get('test/' + n, float('nan')):.1f}" for n in ns) + " |")
    u1 = result.get("untrained_metrics", {}).get("test/R@1", float("nan"))
    t1 = result["metrics"].get("test/R@1", float("nan"))
    lines = ["", f"Test split of the synthetic city ({result['data']}), Recall@N in %:", head, sep, *rows, "",
             f"R@1 gain from training: {t1 - u1:+.1f} points", "", "Stage timings:"]
    lines += [f"  {k:<28s}{v:8.1f} s" for k, v in result["timings_s"].items()]
    lines += [f"  {'wall clock':<28s}{elapsed:8.1f} s", "",
              f"Run directory: {result['output_dir']}",
              f"TensorBoard:   tensorboard --logdir {result['output_dir']}/tensorboard",
              f"Best checkpoint: {result['best_checkpoint']}"]
    return "\n".join(lines)


@hydra.main(version_base="1.3", config_path="../conf", config_name="demo")
@cli_errors
def main(cfg: DictConfig) -> None:
    t0 = time.perf_counter()
    result = train(cfg)
    print(report(result, time.perf_counter() - t0), flush=True)
    if cfg.get("localize_stage", True) and result.get("best_checkpoint"):
        localize_stage(cfg, result["best_checkpoint"])


def localize_stage(cfg: DictConfig, ckpt: str, overrides: tuple[str, ...] = ()) -> dict:
    """End-to-end localisation with the trained checkpoint on ``localize_walks`` (3) default test-district walks."""
    from pathlib import Path

    from hydra import compose

    from src.localization.cli import run_walks

    t0 = time.perf_counter()
    out = Path(str(cfg.paths.output_dir)) / "localize"
    lcfg = compose(config_name="localize", overrides=[f"ckpt_path={ckpt}", f"data.root={cfg.data.root}",
                                                      f"walks={int(cfg.get('localize_walks', 3))}",
                                                      f"output={out}", f"paths.root_dir={cfg.paths.root_dir}",
                                                      *overrides])
    rep = run_walks(lcfg)
    metres = "/".join(f"{s['distance_m']:.0f}" for s in rep["per_seed"])
    print(f"[stage] localize (end to end, {len(rep['per_seed'])} walk(s) of {metres} m) done in "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    return rep


if __name__ == "__main__":
    main()
