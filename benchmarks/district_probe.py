"""Issue 14 probe: what the training district of a synthetic city holds (no rendering).

For the demo's `small` city and for variants given as ``key=value`` overrides, prints per split the
database places / images and queries, how many distinct database places the training queries'
positives cover (within 10 m and 25 m, the eval radius), the scene-classification set of the
pretraining stage (classes = facade styles + park edge + lakeside, views from the train and buffer
districts), and whether each variant's val/test districts are the same as the demo city's
(same database positions and facade styles).

    python benchmarks/district_probe.py --variant train_cols=8,queries_train=800
"""
from __future__ import annotations

import argparse
import json

import numpy as np
from scipy.spatial import cKDTree

from src.data.synthetic.city import SyntheticCity
from src.data.synthetic.config import make_config
from src.data.synthetic.dataset import plan_places, plan_split

#: the city overrides of conf/experiment/demo.yaml (data.overrides)
DEMO = {"condition_mix": {"day": 0.7, "sunset": 0.15, "night": 0.15}, "query_lateral_max": 2.5,
        "occluder_rate": 0.2, "exposure_jitter": 0.2, "repeat_frac": 0.05, "places_train_per_class": 100,
        "queries_val": 400, "queries_test": 1000}


def parse(spec: str) -> dict:
    out = {}
    for item in filter(None, spec.split(",")):
        k, v = item.split("=", 1)
        out[k.strip()] = json.loads(v)
    return out


def describe(overrides: dict, preset: str = "small", base: dict | None = None) -> tuple[dict, SyntheticCity, dict]:
    """(figures, city, split plans) of ``preset`` + ``base`` (default: the demo's overrides) + ``overrides``."""
    city = SyntheticCity(make_config(preset, 0, {**(DEMO if base is None else base), **overrides}))
    plans = {s: plan_split(city, s) for s in ("train", "val", "test")}
    info = {}
    for s, p in plans.items():
        db_xy = np.array([[d["x"], d["y"]] for d in p["db"] if d["place"] is not None])[::int(city.cfg["db_yaws"])]
        q_xy = np.array([[q["x"], q["y"]] for q in p["queries"]])
        tree = cKDTree(db_xy)
        cov = {r: len(set(i for lst in tree.query_ball_point(q_xy, r) for i in lst)) for r in (10.0, 25.0)}
        styles = city.seg_style[np.array(city.col_kind, dtype=object)[city.seg_block[:, 0]] == s]
        info[s] = {"db_places": p["db_places"], "db_images": len(p["db"]), "queries": len(p["queries"]),
                   "places_with_a_query_within_10m": cov[10.0], "places_with_a_query_within_25m": cov[25.0],
                   "distinct_facade_styles": int(len(np.unique(styles))), "facades": int(len(styles))}
    sc = plan_places(city)
    info["scenes"] = {"classes": len(sc["categories"]), "train_views": len(sc["train"]),
                      "names": [c.split("/")[-1] for c in sc["categories"]]}
    return info, city, plans


def same_district(a: tuple, b: tuple, split: str) -> bool:
    (_, ca, pa), (_, cb, pb) = a, b
    xa = np.array([[d["x"] - ca.regions[split].x_range[0], d["y"]] for d in pa[split]["db"]])
    xb = np.array([[d["x"] - cb.regions[split].x_range[0], d["y"]] for d in pb[split]["db"]])
    if xa.shape != xb.shape or not np.allclose(xa, xb, atol=1e-6):
        return False
    sa = ca.seg_style[np.array(ca.col_kind, dtype=object)[ca.seg_block[:, 0]] == split]
    sb = cb.seg_style[np.array(cb.col_kind, dtype=object)[cb.seg_block[:, 0]] == split]
    return sa.shape == sb.shape and bool((sa == sb).all())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", action="append", default=[], help="city overrides k=v,k=v (JSON values)")
    ap.add_argument("--preset", default="small", help="city preset (the demo's overrides are applied on top)")
    args = ap.parse_args()
    base = describe({}, args.preset)
    print(f"demo city ({args.preset} + conf/experiment/demo.yaml overrides):")
    print(json.dumps(base[0], indent=1))
    for spec in args.variant:
        var = describe(parse(spec), args.preset)
        print(f"variant {spec}:")
        print(json.dumps({k: v for k, v in var[0].items() if k != "scenes"}, indent=1))
        print("scene set:", var[0]["scenes"]["classes"], "classes,", var[0]["scenes"]["train_views"], "training views")
        for s in ("val", "test"):
            print(f"  {s} district identical to the demo city's: {same_district(base, var, s)}")


if __name__ == "__main__":
    main()
