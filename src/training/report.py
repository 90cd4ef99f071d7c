"""The demo's report: Recall@N after each training stage side by side, stage timings, where the outputs are."""
from __future__ import annotations

__all__ = ["report"]


def report(result: dict, elapsed: float) -> str:
    """The demo's text. ``result``: :func:`src.training.pipeline.run`'s, plus what :mod:`src.demo` adds from the
    run's config: ``aggregator`` (its class name, e.g. ``NetVLAD``, ``GeM``) and ``kmeans_init`` (whether the
    k-means init ran before the untrained test); without them the model is taken for a k-means NetVLAD."""
    from src.models.complexity import DISPLAY, display_name  # the paper's names; another: <backbone>-<aggregator>
    from src.utils.overrides import shell_override

    ns = [k.split("/", 1)[1] for k in result["metrics"] if k.startswith("test/R@")]
    ns = sorted(set(ns), key=lambda s: int(s[2:]))
    backbone = str(result.get("backbone") or "msgc")
    agg = result.get("aggregator")
    label = display_name(backbone, str(agg)) if agg else DISPLAY.get(backbone, backbone + "-NetVLAD")
    head = f"| {label} | " + " | ".join(ns) + " |"
    sep = "|---|" + "---|" * len(ns)
    rows = []
    agg = str(agg or "NetVLAD")
    init = f"k-means {agg}" if result.get("kmeans_init", True) else f"{agg}, no k-means init"
    table = [(f"untrained (random init, {init})", result.get("untrained_metrics", {}))]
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
    if result.get("data_root") and result.get("best_checkpoint"):
        lines += [f"City:          {result['data_root']}",
                  "Evaluate again on this city: .venv/bin/python -m src.evaluate "
                  f"{shell_override('ckpt_path', result['best_checkpoint'])} "
                  f"{shell_override('data.root', result['data_root'])}"]
    return "\n".join(lines)
