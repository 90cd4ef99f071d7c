"""``python -m src.data.synthetic root=DIR preset=small seed=0 [workers=2] [force=true] [KNOB=VALUE ...]``

Generates (or reuses, when the config is unchanged) the synthetic-city datasets under
``root`` and prints a summary. ``KNOB`` is any key of ``preset_config(preset)``; values are
parsed as JSON when possible (``condition_mix='{"day":1}'``), else taken as strings.
"""
from __future__ import annotations

import json
import sys
import time


def _parse(argv: list[str]) -> dict:
    out = {}
    for a in argv:
        a = a[2:] if a.startswith("--") else a
        if "=" not in a:
            raise SystemExit(f"argument {a!r}: expected KEY=VALUE (e.g. root=data/synthetic preset=small)")
        k, v = a.split("=", 1)
        try:
            out[k.replace("-", "_")] = json.loads(v)
        except ValueError:
            out[k.replace("-", "_")] = v
    return out


def main(argv: list[str] | None = None) -> int:
    from src.utils.errors import DataError

    from .config import preset_config
    from .dataset import prepare, read_manifest

    args = _parse(sys.argv[1:] if argv is None else argv)
    if args.get("help") or args.get("h"):
        print(__doc__)
        return 0
    root = args.pop("root", "data/synthetic")
    preset = str(args.pop("preset", "small"))
    seed = int(args.pop("seed", 0))
    workers = int(args.pop("workers", 2))
    force = str(args.pop("force", "false")).lower() in ("1", "true", "yes")
    progress = str(args.pop("progress", "true")).lower() in ("1", "true", "yes")
    try:
        preset_config(preset)
        t0 = time.perf_counter()
        path = prepare(root, preset=preset, seed=seed, overrides=args, workers=workers, progress=progress,
                       force=force)
        dt = time.perf_counter() - t0
    except (ValueError, DataError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    m = read_manifest(path) or {}
    cfg = m.get("config", {})
    print(f"synthetic city '{preset}' seed {seed} at {path} ({dt:.1f} s this call; "
          f"generated in {m.get('generation_seconds', '?')} s; hash {m.get('hash', '?')[:12]})")
    print(f"  images {cfg.get('image_width')}x{cfg.get('image_height')}, fov {cfg.get('fov_deg')} deg, "
          f"db every {cfg.get('db_spacing')} m x {cfg.get('db_yaws')} yaws")
    for split, s in m.get("splits", {}).items():
        conds = ", ".join(f"{k} {v}" for k, v in s["query_conditions"].items())
        print(f"  {split:5s}: {s['db_places']:4d} places, {s['db_images']:5d} db images, {s['queries']:4d} queries "
              f"({conds})  -> {s['mat']}")
    p = m.get("places365", {})
    if p:
        print(f"  places365: {len(p['classes'])} classes, {p['train_images']} train / {p['val_images']} val "
              f"images ({p['image_size']} px) -> {p['root']}/")
    return 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        raise SystemExit(0)
