"""Model complexity (paper Table 1), the job of ``python -m src.complexity [output=PATH]``.

Prints, for VGG16/AlexNet/MobileNetV3/GhostNet/MSGC-Net each topped with NetVLAD (K=64), the
FLOPS (M) and parameters (M) as the paper reports them, next to the real totals; with
``output=PATH`` writes JSON (per backbone: ``macs_224``, ``params_paper``, ``params_total``,
``params_trainable``, ``descriptor_dim`` plus the extra fields below).

The paper's figures are compared only with the paper's own configuration: the model has the
architecture of ``conf/backbone/<name>.yaml`` topped with ``conf/aggregator/netvlad.yaml`` (another
aggregator, e.g. ``aggregator=gem``, or other backbone options such as MSGC ``widths`` give no paper
figure: the record's ``paper_config`` is false, the table's paper column ``-`` and a line says why).
Rows are named from the backbone and the aggregator (``MSGC-NetVLAD``, ``MSGC-GeM``).

``input_size=[H,W]`` counts at another input size: the ``macs_224*`` fields then hold the MACs at
that size (the record's ``input_size``; the key names stay for the JSON's readers), and the
paper's figures (``paper_*``, ``*_rel_err``, the table's paper column), which are for 224x224,
are left out.

The paper's convention (established by measurement)
---------------------------------------------------
thop (``thop.profile``) on the whole model at 1x3x224x224:

* **MACs** ("FLOPS" in the paper) = multiply-accumulates of the network's ``nn`` modules as
  thop counts them: convolutions (no bias term), BatchNorm (4 per element when affine, as all
  here are: 2 to normalise, 2 for the scale and shift), adaptive average pooling, linear
  layers; ReLU/pooling/functional ops (``torch.cat``, residual ``+``, the NetVLAD softmax and
  aggregation matmul) count zero. The NetVLAD soft-assignment 1x1
  convolution *is* included (it is an ``nn.Conv2d``).
* **Params** = parameters of the leaf modules that thop has a rule for, which leaves out the
  NetVLAD centroids (a parameter of the non-leaf NetVLAD module) and keeps the soft-assignment
  conv (weights + bias).

This rule reproduces the paper's baselines: VGG16 15353.05 / 14.75, AlexNet 658.34 / 2.49,
MobileNetV3 235.29 / 3.03 exactly (to the printed digits), GhostNet 155.62 / 2.73 vs the
paper's 156.31 / 2.73 (-0.44 %). The GhostNet gap is a thop blind spot in timm's
``ghostnet_100``, not a different network: (1) timm computes the SE squeeze with a functional
``x.mean((2, 3))`` where the original (Huawei) implementation has an ``nn.AdaptiveAvgPool2d``
that thop counts ((H*W + 1) * C per SE block: +0.507 M); (2) timm's final ``ConvBnAct`` uses
``BatchNormAct2d``, an ``nn.BatchNorm2d`` subclass that thop's exact-type lookup skips
(+0.188 M MACs at 4 per element, +1,920 params). Counted as the original implementation would
be (``macs_224_ref_impl`` / ``params_paper_ref_impl``, see :func:`timm_reference_rules`):
156.31 M / 2.73 M, the paper's figures.

Real totals (reported next to it)
---------------------------------
* ``macs_224_total``: the paper-convention MACs plus the NetVLAD aggregation that thop cannot
  see: ``sum_i a_ik x_i`` (K*D*N MACs for N local features) and the centroid term (K*D).
* ``macs_224_aten``: ``torch.utils.flop_counter.FlopCounterMode`` (aten-level) FLOPs / 2 —
  every convolution *and* matrix product, i.e. including the NetVLAD aggregation ``bmm``
  (K*D*N MACs) — but no BatchNorm/activation/element-wise work.
* ``params_total``: all parameters including the NetVLAD centroids (K*D).
* ``params_trainable``: parameters with ``requires_grad`` under the configured freezing
  (``backbone.trainable_from``; VGG16 trains conv5 on by default, the NetVLAD protocol).
"""
from __future__ import annotations

import copy
import functools
import warnings
from pathlib import Path
from typing import Any, Mapping

import torch
import torch.nn as nn

PAPER_TABLE1 = {  # paper Table 1: FLOPS (M) at 224x224, params (M)
    "vgg16": (15353.05, 14.75),
    "alexnet": (658.34, 2.49),
    "mobilenetv3": (235.29, 3.03),
    "ghostnet": (156.31, 2.73),
    "msgc": (181.24, 1.11),
}
DISPLAY = {"vgg16": "VGG16-NetVLAD", "alexnet": "AlexNet-NetVLAD", "mobilenetv3": "MobileNetV3-NetVLAD",
           "ghostnet": "GhostNet-NetVLAD", "msgc": "MSGC-NetVLAD"}
BACKBONE_DISPLAY = {k: v.removesuffix("-NetVLAD") for k, v in DISPLAY.items()}  # the backbone's own name
_CONF = Path(__file__).resolve().parents[2] / "conf"


def aggregator_name(target_or_module: Any) -> str:
    """The aggregator's class name (``NetVLAD``, ``GeM``) from a module, a class or a ``_target_`` string."""
    if isinstance(target_or_module, str):
        return target_or_module.rsplit(".", 1)[-1]
    cls = target_or_module if isinstance(target_or_module, type) else type(target_or_module)
    return cls.__name__


def display_name(backbone: str, aggregator: str | None = None) -> str:
    """A model's label from its backbone (the paper's spelling where it has one) and its aggregator's class
    name: ``MSGC-NetVLAD``, ``MSGC-GeM``, ``tinycnn-NetVLAD``. ``aggregator=None``: the paper's name
    (``DISPLAY``), else ``backbone`` as it is (a record without an aggregator)."""
    if aggregator is None:
        return DISPLAY.get(backbone, backbone)
    return f"{BACKBONE_DISPLAY.get(backbone, backbone)}-{aggregator}"


def _structure(module: nn.Module) -> str:
    """Every sub-module's name, class and ``extra_repr`` (channels, kernel sizes, strides, dilations, groups):
    the rule of :func:`src.retrieval.index.architecture_fingerprint` (not imported: it pulls in the data
    stack), so weights and ``requires_grad`` (``trainable_from``) do not count."""
    return "\n".join(f"{n}|{type(m).__module__}.{type(m).__qualname__}|{m.extra_repr()}"
                     for n, m in module.named_modules())


def _architecture(model: nn.Module) -> tuple[str, str]:
    return _structure(model.backbone), _structure(model.aggregator)


@functools.lru_cache(maxsize=None)
def _paper_architecture(name: str) -> tuple[str, str] | None:
    """The architecture (backbone, aggregator) of the paper's ``name`` model: ``conf/backbone/<name>.yaml``
    with ``conf/aggregator/netvlad.yaml`` (built once per process, without weights); None when absent."""
    from omegaconf import OmegaConf

    from src.models.place_model import build_place_model, without_weights

    bfile, afile = _CONF / "backbone" / f"{name}.yaml", _CONF / "aggregator" / "netvlad.yaml"
    if name not in PAPER_TABLE1 or not bfile.is_file() or not afile.is_file():
        return None
    bcfg = without_weights(OmegaConf.to_container(OmegaConf.load(bfile), resolve=True))
    bcfg["trainable_from"] = None
    return _architecture(build_place_model(bcfg, OmegaConf.to_container(OmegaConf.load(afile), resolve=True)))


def is_paper_config(model: nn.Module, name: str | None) -> bool:
    """Whether ``model`` is the paper's ``name`` model (Table 1 has figures for it): the architecture of
    ``conf/backbone/<name>.yaml`` topped with ``conf/aggregator/netvlad.yaml`` (every module's class and
    options; not the weights, ``trainable_from`` nor a per-image ``input_norm``, which thop does not count),
    without PCA. ``name`` alone (a label) is not enough: ``aggregator=gem`` or other MSGC ``widths`` under the
    label ``msgc`` are other networks."""
    if name not in PAPER_TABLE1 or getattr(model, "pca", None) is not None:
        return False
    return _architecture(model) == _paper_architecture(name)


def thop_counts(model: nn.Module, input_size: tuple[int, int] = (224, 224),
                custom_ops: Mapping[type, Any] | None = None) -> tuple[float, float]:
    """Paper-convention ``(MACs, params)`` of ``model`` (thop on a copy, 1x3xHxW input)."""
    import thop

    m = copy.deepcopy(model).eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        macs, params = thop.profile(m, inputs=(torch.randn(1, 3, *input_size),), verbose=False,
                                    custom_ops=dict(custom_ops or {}))
    return float(macs), float(params)


def aten_macs(model: nn.Module, input_size: tuple[int, int] = (224, 224)) -> tuple[float, tuple[int, ...] | None]:
    """MACs of all convolutions and matrix products (FlopCounterMode FLOPs / 2).

    Also returns the backbone's output shape when ``model`` has a ``backbone`` (None otherwise).
    """
    from torch.utils.flop_counter import FlopCounterMode

    was = model.training
    model.eval()
    shape: list[tuple[int, ...]] = []
    bb = getattr(model, "backbone", None)
    hook = bb.register_forward_hook(lambda m, i, o: shape.append(tuple(o.shape))) if bb is not None else None
    counter = FlopCounterMode(display=False)
    try:
        with torch.no_grad(), counter:
            model(torch.randn(1, 3, *input_size))
    finally:
        if hook is not None:
            hook.remove()
        model.train(was)
    return counter.get_total_flops() / 2.0, (shape[0] if shape else None)


def netvlad_aggregation_macs(model: nn.Module, feature_shape: tuple[int, ...] | None) -> float:
    """MACs of NetVLAD's functional aggregation: ``K*D*N + K*D`` (0 for other aggregators)."""
    agg = getattr(model, "aggregator", None)
    if not hasattr(agg, "num_clusters") or feature_shape is None:
        return 0.0
    n = int(feature_shape[2] * feature_shape[3])
    return float(agg.num_clusters * agg.dim * (n + 1))


def timm_reference_rules() -> dict[type, Any]:
    """thop rules that count timm's GhostNet as the original (Huawei) implementation would be.

    * ``SqueezeExcite``: timm squeezes with a functional ``x.mean((2, 3))``; the original uses
      ``nn.AdaptiveAvgPool2d``, which thop counts as ``(H*W + 1) * C``.
    * ``BatchNormAct2d`` (timm's BN+activation of the final 1x1 ``ConvBnAct``): thop matches
      module types exactly, so this ``nn.BatchNorm2d`` subclass (with a child activation) is
      silently skipped (ops *and* its 2*C parameters); the original uses ``nn.BatchNorm2d``, which
      thop counts as 4 MACs per element (affine).
    """
    from timm.layers import BatchNormAct2d
    from timm.models._efficientnet_blocks import SqueezeExcite

    def count_se(m: nn.Module, x: tuple[torch.Tensor], y: torch.Tensor) -> None:
        b, c, h, w = x[0].shape
        ops = (h * w + 1) * b * c  # thop's adaptive-avg-pool rule: (kernel + 1) * output elements
        for conv in (m.conv_reduce, m.conv_expand):
            ops += b * conv.out_channels * (conv.in_channels // conv.groups)
        m.total_ops += torch.DoubleTensor([ops])

    def count_bn_act(m: nn.Module, x: tuple[torch.Tensor], y: torch.Tensor) -> None:
        m.total_ops += torch.DoubleTensor([4 * x[0].numel()])  # thop's affine BatchNorm rule (2 x 2 per element)

    return {SqueezeExcite: count_se, BatchNormAct2d: count_bn_act}


def model_complexity(model: nn.Module, name: str | None = None,
                     input_size: tuple[int, int] = (224, 224)) -> dict[str, Any]:
    """Complexity record of a :class:`~src.models.place_model.PlaceModel`.

    The ``macs_224*`` fields are the MACs at ``input_size`` (recorded as ``input_size``); the
    paper's Table 1 figures and the relative errors are added only at 224x224, their size, and only when the
    model is the paper's ``name`` configuration (:func:`is_paper_config`, recorded as ``paper_config``).
    """
    macs, params = thop_counts(model, input_size)
    aten, fshape = aten_macs(model, input_size)
    paper = is_paper_config(model, name)
    rec: dict[str, Any] = {
        "macs_224": macs / 1e6,
        "params_paper": params / 1e6,
        "params_total": sum(p.numel() for p in model.parameters()) / 1e6,
        "params_trainable": sum(p.numel() for p in model.parameters() if p.requires_grad) / 1e6,
        "descriptor_dim": int(model.descriptor_dim),
        "macs_224_total": (macs + netvlad_aggregation_macs(model, fshape)) / 1e6,
        "macs_224_aten": aten / 1e6,
        "local_dim": int(model.backbone.out_channels),
        "input_size": list(input_size),
        "aggregator": aggregator_name(model.aggregator),
        "paper_config": paper,  # the paper's backbone + NetVLAD: Table 1 has figures for it
    }
    if name == "ghostnet":
        ref_macs, ref_params = thop_counts(model, input_size, timm_reference_rules())
        rec["macs_224_ref_impl"], rec["params_paper_ref_impl"] = ref_macs / 1e6, ref_params / 1e6
    if paper and tuple(input_size) == (224, 224):
        pm, pp = PAPER_TABLE1[name]
        rec["paper_macs"], rec["paper_params"] = pm, pp
        rec["macs_rel_err"] = rec["macs_224"] / pm - 1.0
        rec["params_rel_err"] = rec["params_paper"] / pp - 1.0
    return rec


def complexity_table(models: Mapping[str, Mapping], aggregator: Mapping,
                     input_size: tuple[int, int] = (224, 224)) -> dict[str, dict[str, Any]]:
    """Build every ``name -> backbone cfg`` with the aggregator cfg and count it."""
    from src.models.place_model import build_place_model
    from src.utils.errors import DataError

    out: dict[str, dict[str, Any]] = {}
    for name, bcfg in models.items():
        from src.models.place_model import without_weights

        bcfg = without_weights(bcfg)  # counting needs no weights (only the weight options the class has)
        try:
            model = build_place_model(bcfg, aggregator)
        except (ValueError, KeyError) as exc:  # a bad architecture option: one line naming the model's key
            if isinstance(exc, DataError):
                raise
            msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)  # no KeyError quotes
            raise DataError(None, f"models.{name}: {msg}") from None
        out[name] = model_complexity(model, str(bcfg.get("name", name)).lower(), input_size)
    return out


def markdown_table(results: Mapping[str, Mapping[str, Any]]) -> str:
    """Table 1 layout plus the real totals."""
    head = ("| Model | FLOPS (M) | Params (M) | paper FLOPS / Params | total MACs incl. aggregation (M) "
            "| params total (M) | params trainable (M) | descriptor dim |\n"
            "|---|---:|---:|---:|---:|---:|---:|---:|\n")
    rows = []
    for name, r in results.items():
        paper = (f"{r['paper_macs']:.2f} / {r['paper_params']:.2f}" if "paper_macs" in r else "-")
        rows.append(f"| {display_name(name, r.get('aggregator'))} | {r['macs_224']:.2f} | {r['params_paper']:.2f} | "
                    f"{paper} | "
                    f"{r['macs_224_total']:.2f} | {r['params_total']:.3f} | {r['params_trainable']:.3f} | "
                    f"{r['descriptor_dim']} |")
    return head + "\n".join(rows) + "\n"


def run_complexity(cfg: Any) -> dict[str, dict[str, Any]]:
    """Run from a (Hydra) config with ``models``, ``aggregator``, ``input_size``, ``output``."""
    from omegaconf import OmegaConf

    from src.utils.io import atomic_write_json

    from src.utils.errors import DataError
    from src.utils.validate import check_int, check_size, check_writable

    check_size(cfg, "input_size")
    check_int(cfg, "num_threads", lo=1)
    if cfg.get("output"):
        check_writable(cfg.output, "output")
    torch.set_num_threads(int(cfg.get("num_threads", 2)))
    models = OmegaConf.to_container(cfg.models, resolve=True)
    selected = cfg.get("only")
    if selected is not None:
        names = [selected] if isinstance(selected, str) else list(selected)
        unknown = [n for n in names if n not in models]
        if unknown or not names:
            raise DataError(None, f"only={names}: {'unknown model ' + repr(unknown[0]) if unknown else 'empty selection'}"
                                  f" (choose from {sorted(models)})")
        models = {k: v for k, v in models.items() if k in set(names)}
    results = complexity_table(models, OmegaConf.to_container(cfg.aggregator, resolve=True),
                               tuple(cfg.input_size))
    print(markdown_table(results), end="")
    print("FLOPS/Params: paper convention (thop MACs of the nn modules; params without NetVLAD centroids). "
          "total MACs: that plus the NetVLAD aggregation matmul; params total includes the centroids.")
    if tuple(cfg.input_size) == (224, 224):
        for name, r in results.items():
            if not r.get("paper_config"):
                print(f"{display_name(name, r.get('aggregator'))}: no paper figure (Table 1 is for the paper's "
                      "backbones as in conf/backbone/<name>.yaml topped with conf/aggregator/netvlad.yaml; this "
                      "model's backbone options or aggregator differ)")
    else:
        print(f"MACs at {cfg.input_size[0]}x{cfg.input_size[1]} input (JSON keys macs_224* kept); the paper's "
              f"figures are for 224x224 and are not compared.")
    if cfg.get("output"):
        atomic_write_json(Path(cfg.output), results)
        print(f"wrote {cfg.output}")
    return results
