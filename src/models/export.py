"""Deployment export, the job of ``python -m src.export ckpt_path=CKPT format=onnx [output=PATH]``.

Loads the fine-tuned model with :func:`src.models.place_model.load_place_model` and writes a
descriptor model: input ``images`` ``(B, 3, H, W)`` float32, ImageNet-normalised (mean
0.485/0.456/0.406, std 0.229/0.224/0.225), dynamic batch and image size; output
``descriptors`` ``(B, D)`` float32, unit L2 norm. Formats: ``onnx`` (the TorchScript-based
ONNX exporter with dynamic axes) and ``torchscript`` (``torch.jit.trace``); the runtime's
output is checked against torch before the file is moved into place. ``output`` may not be the
checkpoint itself (the default, the checkpoint path with ``.onnx`` / ``.pt``, would be for a
``.pt`` checkpoint and ``format=torchscript``).

With ``fuse_dilations=true`` the parallel dilated branches of MSGC-Net are folded into one
identical convolution before export (see :meth:`src.models.backbones.msgc.MSGCModule.fuse_dilations`).
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import torch
import torch.nn as nn

from src.utils.errors import DataError
from src.utils.io import atomic_path

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
FORMATS = {"onnx": ".onnx", "torchscript": ".pt"}


def onnx_opset_range() -> tuple[int, int]:
    """The ONNX opsets this torch's exporter accepts, ``(lowest, highest)`` (torch 2.14: 7 .. 23)."""
    try:
        from torch.onnx import _constants as c

        return int(c.ONNX_MIN_OPSET), int(c.ONNX_MAX_OPSET)
    except (ImportError, AttributeError):  # pragma: no cover - a torch without these private constants
        return 7, 20


def check_opset(opset: Any) -> int:
    """``opset`` as an int in :func:`onnx_opset_range`, or a one-line DataError (before any export work:
    torch's own refusal of ``opset=24`` is a ~380-line traceback)."""
    lo, hi = onnx_opset_range()
    if not isinstance(opset, int) or isinstance(opset, bool) or not lo <= opset <= hi:
        raise DataError(None, f"opset={opset!r}: the ONNX exporter of torch {torch.__version__.split('+')[0]} "
                              f"supports opsets {lo} to {hi} (default 17)")
    return opset


@contextlib.contextmanager
def _native_output_on_success() -> Iterator[None]:
    """Hold back what native code writes to file descriptors 1 and 2 meanwhile: passed on when the block
    succeeds, dropped when it raises. torch's TorchScript-based ONNX exporter dumps its whole IR graph to
    stdout (``Torch IR graph at exception: ...``, hundreds of lines: it enables its log for every export)
    before raising, which would bury the one-line error."""
    with contextlib.ExitStack() as stack:
        held: list[tuple[int, int, Any]] = []  # (fd, saved copy, buffer)
        for fd, stream in ((1, sys.stdout), (2, sys.stderr)):
            try:
                stream.flush()
                saved = os.dup(fd)
            except (OSError, ValueError, AttributeError):  # no usable fd: nothing to hold back there
                continue
            buf = stack.enter_context(tempfile.TemporaryFile())
            os.dup2(buf.fileno(), fd)
            held.append((fd, saved, buf))
        ok = False
        try:
            yield
            ok = True
        finally:
            for fd, saved, buf in held:
                with contextlib.suppress(OSError, ValueError, AttributeError):
                    (sys.stdout if fd == 1 else sys.stderr).flush()
                os.dup2(saved, fd)
                os.close(saved)
                if ok:
                    buf.seek(0)
                    data = buf.read()
                    if data:
                        os.write(fd, data)


def _export_onnx(model: nn.Module, dummy: torch.Tensor, path: Path, opset: int) -> None:
    kwargs: dict[str, Any] = dict(input_names=["images"], output_names=["descriptors"], opset_version=opset)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            torch.onnx.export(model, (dummy,), str(path), dynamo=False, do_constant_folding=True,
                              dynamic_axes={"images": {0: "batch", 2: "height", 3: "width"},
                                            "descriptors": {0: "batch"}}, **kwargs)
        except TypeError:  # a torch without the TorchScript-based exporter
            dim = torch.export.Dim.AUTO
            torch.onnx.export(model, (dummy,), str(path), dynamo=True, external_data=False,
                              dynamic_shapes={"x": {0: dim, 2: dim, 3: dim}}, **kwargs)


def _add_metadata(path: Path, meta: dict[str, Any]) -> None:
    import onnx

    m = onnx.load(str(path))
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, json.dumps(v)
    onnx.save(m, str(path))


def onnx_parity(model: nn.Module, onnx_path: str | Path, x: torch.Tensor) -> float:
    """Largest cosine distance between onnxruntime and torch descriptors for input ``x``."""
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    out = sess.run(None, {sess.get_inputs()[0].name: x.numpy().astype(np.float32)})[0]
    with torch.no_grad():
        ref = model(x).numpy()
    cos = (out * ref).sum(1) / (np.linalg.norm(out, axis=1) * np.linalg.norm(ref, axis=1))
    return float(np.max(1.0 - cos))


def _parity(model: nn.Module, path: Path, fmt: str, size: tuple[int, int]) -> float:
    """Largest cosine distance between the exported file at ``path`` and ``model`` on a fixed batch of 2."""
    x = torch.randn(2, 3, *size, generator=torch.Generator().manual_seed(0))
    if fmt == "onnx":
        return onnx_parity(model, path, x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = torch.jit.load(str(path))
    with torch.no_grad():
        a, b = loaded(x), model(x)
    return float((1 - torch.nn.functional.cosine_similarity(a, b, dim=1)).max())


def export_model(model: nn.Module, output: str | Path, fmt: str = "onnx",
                 image_size: tuple[int, int] = (224, 224), opset: int = 17, check: bool = True,
                 tolerance: float = 1e-4, check_size: tuple[int, int] | None = None) -> dict[str, Any]:
    """Export ``model`` (eval mode, CPU) and optionally verify it.

    Returns a dict with ``path``, ``format``, ``descriptor_dim`` and (when checked)
    ``max_cosine_distance`` measured on a random batch of 2 at ``check_size`` (default: a
    size different from ``image_size``, to exercise the dynamic axes). The check runs on the
    temporary file before it is renamed onto ``output``: when it exceeds ``tolerance`` a
    :class:`~src.utils.errors.DataError` naming ``output`` is raised, nothing is written and a
    file already at ``output`` is left as it was.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; choose one of {sorted(FORMATS)}")
    model = model.cpu().eval()
    out = Path(output)
    dummy = torch.randn(1, 3, *image_size)
    with torch.no_grad():
        dim = int(model(dummy).shape[1])
    meta = {"descriptor_dim": dim, "input": "images (B,3,H,W) float32 RGB, ImageNet-normalised",
            "mean": IMAGENET_MEAN, "std": IMAGENET_STD, "output": "descriptors (B,D) unit L2 norm"}
    info: dict[str, Any] = {"path": str(out), "format": fmt, "descriptor_dim": dim}
    if fmt == "onnx":
        check_opset(opset)
    # torch.jit.save names the archive inside the file after the file's stem: the temporary of an output without
    # a suffix (``.tmp-XXXX``) has none ("invalid file name"), so it gets the format's suffix (``.tmp-XXXX.pt``)
    with atomic_path(out, suffix=out.suffix or FORMATS[fmt]) as tmp:
        if fmt == "onnx":
            try:
                with _native_output_on_success():
                    _export_onnx(model, dummy, tmp, opset)
            except Exception as exc:  # noqa: BLE001 - e.g. an operator the opset lacks (expand_as at opset 7)
                from src.utils.validate import torch_error_line

                raise DataError(out, f"ONNX export with opset {opset} failed ({type(exc).__name__}: "
                                     f"{torch_error_line(exc)}); try another opset= (default 17); "
                                     "nothing written") from exc
            _add_metadata(tmp, meta)
        else:
            with warnings.catch_warnings(), torch.no_grad():
                warnings.simplefilter("ignore")
                traced = torch.jit.trace(model, dummy, check_trace=False)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                torch.jit.save(traced, str(tmp), _extra_files={"meta.json": json.dumps(meta)})
        if check:  # verify the temporary file; only a verified export reaches ``out``
            dist = _parity(model, tmp, fmt, check_size or (image_size[0] + 32, image_size[1] + 64))
            info["max_cosine_distance"] = dist
            if not dist < tolerance:
                raise DataError(out, f"exported {fmt} model differs from torch (max cosine distance "
                                     f"{dist:.2e} >= tolerance {tolerance:.0e}); nothing written")
    return info


def _same_file(a: str | Path, b: str | Path) -> bool:
    """``a`` and ``b`` name one file: the same resolved path, or (both existing) a hard or symbolic link."""
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        return pa.samefile(pb)
    except OSError:  # one of them does not exist
        return False


def run_export(cfg: Any) -> dict[str, Any]:
    """Entry from a (Hydra) config: ckpt_path, format, output, image_size, opset, fuse_dilations, check."""
    from src.models.place_model import load_place_model

    from src.utils.runtime import require_values
    from src.utils.validate import (check_bool, check_checkpoint, check_choice, check_float, check_int, check_size,
                                    check_writable)

    require_values(cfg)
    fmt = str(check_choice(cfg, "format", sorted(FORMATS)))
    check, fuse = check_bool(cfg, "check"), check_bool(cfg, "fuse_dilations", default=False)  # check=no: an error
    check_checkpoint(cfg.ckpt_path, "ckpt_path", kinds=("finetune",),
                     hint=": export needs a place model (backbone + NetVLAD)")
    check_size(cfg, "image_size")
    if fmt == "onnx":
        check_opset(cfg.opset)
    else:
        check_int(cfg, "opset", lo=7)  # unused by torchscript
    check_float(cfg, "tolerance", lo=0.0)
    check_int(cfg, "num_threads", lo=1)
    output = str(cfg.get("output") or Path(cfg.ckpt_path).with_suffix(FORMATS[fmt]))
    check_writable(output, "output")
    if _same_file(output, cfg.ckpt_path):
        raise DataError(output, "output would overwrite the input checkpoint (ckpt_path); pass another output=PATH")
    torch.set_num_threads(int(cfg.get("num_threads", 2)))
    model = load_place_model(cfg.ckpt_path)
    if fuse and hasattr(model.backbone, "fuse_dilations"):
        model.backbone.fuse_dilations()
    info = export_model(model, output, fmt, tuple(cfg.image_size), int(cfg.opset), check,
                        float(cfg.tolerance))
    msg = f"wrote {info['path']} ({fmt}, descriptor dim {info['descriptor_dim']})"
    if "max_cosine_distance" in info:
        msg += f"; runtime vs torch max cosine distance {info['max_cosine_distance']:.2e}"
    print(msg)
    return info
