"""Validate a run's inputs before any work: one :class:`DataError` line naming the key or file.

* values: :func:`check_int`, :func:`check_float`, :func:`check_choice`, :func:`check_size`,
  :func:`check_int_list` (type and range; ``trainer.max_epochs=abc`` or ``batch_size=0`` fail here,
  not as a bare AssertionError deep inside Lightning);
* outputs: :func:`check_writable` (the parent is a folder we may write to; checked before an
  evaluation, not after it);
* checkpoints: :func:`checkpoint_info` / :func:`check_checkpoint` read a checkpoint once
  (:func:`load_checkpoint`: ``weights_only=True``, allowing only the types this project's own checkpoints
  hold; anything else is refused unless ``PDR_VPR_TRUST_CHECKPOINTS=1``) and tell its kind -- ``finetune``
  (a place model: ``model_cfg`` + ``model.*`` weights), ``pretrain`` (scene classifier: ``backbone_cfg`` +
  ``num_classes``) or ``plain`` (a bare state dict) -- and its backbone, so the wrong kind or backbone is
  named before loading.
"""
from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from omegaconf import DictConfig, ListConfig, OmegaConf

from src.utils.errors import DataError

_MISSING = object()


def _get(cfg: DictConfig, key: str, default: Any = _MISSING) -> Any:
    value = OmegaConf.select(cfg, key, default=default, throw_on_missing=False)
    if value is _MISSING:
        raise DataError(None, f"config key '{key}' is missing")
    return value


def _bad(key: str, value: Any, expected: str) -> DataError:
    return DataError(None, f"{key}={value!r}: expected {expected}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def finite_number(where: str, name: str, value: Any) -> float:
    """``float(value)`` for a Python API argument, or a ValueError ``"<where>: <name> must be a finite
    number, got ..."`` (the streaming classes' constructor and push checks)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be a finite number, got {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: {name} must be a finite number, got {value!r}")
    return v


def check_int(cfg: DictConfig, key: str, lo: int | None = None, hi: int | None = None,
              allow_none: bool = False) -> int | None:
    v = _get(cfg, key, None if allow_none else _MISSING)
    if v is None and allow_none:
        return None
    rng = ("" if lo is None and hi is None else
           f" >= {lo}" if hi is None else f" <= {hi}" if lo is None else f" in [{lo}, {hi}]")
    if not _is_int(v) or (lo is not None and v < lo) or (hi is not None and v > hi):
        raise _bad(key, v, f"an integer{rng}" + (" or null" if allow_none else ""))
    return v


def check_float(cfg: DictConfig, key: str, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False, allow_none: bool = False) -> float | None:
    v = _get(cfg, key, None if allow_none else _MISSING)
    if v is None and allow_none:
        return None
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)  # not inf / nan
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v <= hi
    if not ok:
        lo_s = "" if lo is None else (f" > {lo}" if lo_open else f" >= {lo}")
        hi_s = "" if hi is None else f" <= {hi}"
        raise _bad(key, v, f"a finite number{lo_s}{' and' if lo_s and hi_s else ''}{hi_s}")
    return float(v)


def check_bool(cfg: DictConfig, key: str, default: Any = _MISSING) -> bool:
    """``true`` / ``false`` only (a string such as ``no`` is an error, not a non-empty, i.e. true, value).
    ``default``: the value of an absent key (without it, an absent key is an error)."""
    v = _get(cfg, key, default)
    if not isinstance(v, bool):
        raise _bad(key, v, "true or false")
    return v


def check_choice(cfg: DictConfig, key: str, choices: Iterable[Any]) -> Any:
    v = _get(cfg, key)
    choices = list(choices)
    if v not in choices:
        raise _bad(key, v, "one of " + ", ".join(str(c) for c in choices))
    return v


def check_device(cfg: DictConfig, key: str = "device") -> str:
    """``auto``, ``cpu`` or ``cuda``; ``cuda`` only where a CUDA device is available (one line otherwise)."""
    v = check_choice(cfg, key, ("auto", "cpu", "cuda"))
    if v == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise DataError(None, f"{key}=cuda: no CUDA device is available (use {key}=auto or cpu)")
    return v


def check_size(cfg: DictConfig, key: str, min_side: int = 32, allow_none: bool = False,
               allow_int: bool = False) -> tuple[int, int] | int | None:
    """``[H, W]`` of positive integers, each at least ``min_side`` (the backbones downsample by 16-32)."""
    v = _get(cfg, key, None if allow_none else _MISSING)
    if v is None and allow_none:
        return None
    if allow_int and _is_int(v):
        if v < min_side:
            raise _bad(key, v, f"a side of at least {min_side} pixels")
        return v
    seq = list(v) if isinstance(v, (list, tuple, ListConfig)) else None
    if seq is None or len(seq) != 2 or not all(_is_int(s) for s in seq):
        raise _bad(key, OmegaConf.to_container(v) if isinstance(v, ListConfig) else v, "[H, W], two integers")
    if min(seq) < min_side:
        raise _bad(key, seq, f"[H, W] with both sides at least {min_side} pixels")
    return int(seq[0]), int(seq[1])


def check_int_list(cfg: DictConfig, key: str, lo: int = 1) -> list[int]:
    v = _get(cfg, key)
    seq = list(v) if isinstance(v, (list, tuple, ListConfig)) else None
    if not seq or not all(_is_int(s) and s >= lo for s in seq):
        raise _bad(key, OmegaConf.to_container(v) if isinstance(v, ListConfig) else v,
                   f"a non-empty list of integers >= {lo}")
    return [int(s) for s in seq]


def check_limit(cfg: DictConfig, key: str) -> None:
    """Lightning's ``limit_*_batches``: an int >= 0 (batches) or a float in [0, 1] (fraction)."""
    v = _get(cfg, key, None)
    if v is None:
        return
    if _is_int(v) and v >= 0:
        return
    if isinstance(v, float) and 0.0 <= v <= 1.0:
        return
    raise _bad(key, v, "an integer >= 0 (batches) or a fraction in [0, 1]")


def given_path(value: Any) -> Path:
    """A path option as the user gave it (``output=``, ``recording=``), with ``~`` / ``~user`` expanded as the
    shell would have (one meaning of ``~`` everywhere, not a folder literally named ``~``)."""
    return Path(os.path.expanduser(str(value)))


def names_a_folder(value: Any) -> bool:
    """The option's text ends in ``/``: the user means a folder (``Path`` would drop the slash)."""
    return str(value).endswith(("/", os.sep))


def _check_creatable(p: Path, start: Path, key: str) -> None:
    """The first existing folder at or above ``start`` is a writable folder (so ``p`` can be created). A
    path that cannot be looked up (a name over 255 bytes, a symlink loop) is a one-line DataError."""
    from src.utils.io import stat_path

    anc = start
    while (st := stat_path(anc, key=key)) is None and anc != anc.parent:
        anc = anc.parent
    if st is None or not stat.S_ISDIR(st.st_mode):
        raise DataError(p, f"{key}: cannot create it, {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise DataError(p, f"{key}: folder {anc} is not writable")


def check_writable(path: str | Path, key: str) -> Path:
    """``path`` can be created: not a folder, not an existing device / FIFO / socket (writing there would
    replace that node with a regular file: ``output=/dev/null``), and its first existing ancestor is a
    writable folder. A path that cannot be looked up (a part over 255 bytes, a symlink loop) is a one-line
    DataError naming it and the reason (:func:`src.utils.io.stat_path`)."""
    from src.utils.io import special_file_kind

    p = Path(path)
    kind = special_file_kind(p, key=key)
    if kind == "a folder":
        raise DataError(p, f"{key} is a folder, expected a file path")
    if kind is not None:
        raise DataError(p, f"{key}: not a regular file ({kind}): give a file path")
    _check_creatable(p, p.parent, key)
    return p


def check_writable_dir(path: str | Path, key: str) -> Path:
    """``path`` is an output folder that exists or can be created: not a file, and its first existing
    ancestor is a writable folder (checked before a run, so a run never ends on an unwritable output). A path
    that cannot be looked up (a part over 255 bytes, a symlink loop) is a one-line DataError."""
    from src.utils.io import special_file_kind, stat_path

    p = Path(path)
    st = stat_path(p, key=key)
    if st is not None and not stat.S_ISDIR(st.st_mode):
        kind = special_file_kind(p)
        raise DataError(p, f"{key} is {kind or 'a file'}, expected a folder")
    _check_creatable(p, p, key)
    return p



def in_multirun() -> bool:
    """True inside one job of a Hydra multirun (``-m``); False in a single run or outside Hydra."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        return HydraConfig.get().mode == RunMode.MULTIRUN
    except Exception:  # HydraConfig not set: called from Python, not by a Hydra app
        return False


def _job_dir(cfg: DictConfig) -> Path | None:
    """The multirun job's own folder: ``paths.output_dir``, else Hydra's ``runtime.output_dir`` (apps without
    a ``paths`` group: src.complexity, src.bench, src.export); None when neither is known."""
    d = OmegaConf.select(cfg, "paths.output_dir", default=None, throw_on_missing=False)
    if d is None:
        try:
            from hydra.core.hydra_config import HydraConfig

            d = HydraConfig.get().runtime.output_dir
        except Exception:  # HydraConfig not set
            d = None
    return Path(str(d)).expanduser().resolve() if d else None


def _sweep_combines() -> bool:
    """True when the running app has a Hydra callback (CombineResults / CombineLocalize) that writes the
    sweep folder's combined.md at the end of a multirun."""
    try:
        from hydra.core.hydra_config import HydraConfig

        cbs = HydraConfig.get().callbacks or {}
        return any("Combine" in str((cb or {}).get("_target_", "")) for cb in cbs.values())
    except Exception:  # HydraConfig not set
        return False


def check_sweep_output(cfg: DictConfig, target: str | Path | None = None, key: str = "output",
                       instead: str | None = None) -> None:
    """In a multirun, an ``output=`` (``key``) outside the job's own folder (``paths.output_dir``, or Hydra's
    ``runtime.output_dir``) is the same path for every job, each overwriting the previous job's results
    (and the sweep's combined table finds none): a one-line DataError before any work. ``target``: the
    path the app derives from ``output`` (default: ``output`` itself); ``instead``: what the app does
    without ``key`` (default: each job writes into its own folder, and -- for an app with a combine
    callback -- the sweep folder gets combined.md)."""
    if not cfg.get(key) or not in_multirun():
        return
    out = Path(str(target if target is not None else cfg.get(key))).expanduser().resolve()
    job_dir = _job_dir(cfg)
    if job_dir is not None and (job_dir == out or job_dir in out.parents):
        return
    if instead is None:
        instead = "each job writes into its own folder" + (", and the sweep folder gets combined.md"
                                                           if _sweep_combines() else "")
    raise DataError(None, f"{key}={cfg.get(key)}: in a multirun (-m) every job would write this same output, "
                          f"each overwriting the previous job's results; leave {key}= "
                          f"{'unset' if key == 'out' else 'out'}: {instead}")


def check_output_dir(cfg: DictConfig) -> Path:
    """The app's output folder (``output=``, ``~`` expanded, else the run folder ``paths.output_dir``), checked
    by :func:`check_writable_dir` (and, in a multirun, :func:`check_sweep_output`) before the run."""
    check_sweep_output(cfg)
    return check_writable_dir(given_path(cfg.output) if cfg.get("output") else Path(str(cfg.paths.output_dir)),
                              "output")

# ------------------------------------------------------------------------------- checkpoints ----

_ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def torch_error_line(exc: BaseException, limit: int = 160) -> str:
    """A short one-line summary of a (torch) exception's message: ANSI escapes removed (torch.load's
    "Weights only load failed" text has bold escapes), for a weights-only refusal its ``WeightsUnpickler
    error`` (e.g. ``Unsupported global: GLOBAL functools.partial``), else the first sentence of the first
    line, at most ``limit`` characters ("..." when cut)."""
    text = _ANSI.sub("", str(exc)).strip()
    m = re.search(r"WeightsUnpickler error:\s*(.+?)(?: was not an allowed global|\s+Please |\n\n|$)", text, re.S)
    if m and m.group(1).strip():
        line = "weights-only load refused: " + " ".join(m.group(1).split())
    else:
        first = text.splitlines()[0].strip() if text else ""
        cut = re.search(r"(?<=[.!?])\s", first)
        line = first[:cut.start()] if cut else first
    line = line.rstrip()
    return line if len(line) <= limit else line[:limit - 3].rstrip() + "..."


TRUST_ENV = "PDR_VPR_TRUST_CHECKPOINTS"


class CheckpointRefused(DataError):
    """A checkpoint holding a pickled type the weights-only load refuses (:func:`load_checkpoint`)."""


def trust_checkpoints() -> bool:
    """Whether the user opted in (``PDR_VPR_TRUST_CHECKPOINTS=1``) to the full, unsafe unpickling of a
    checkpoint that the weights-only load refuses."""
    return os.environ.get(TRUST_ENV, "").strip().lower() in ("1", "true", "yes")


def _own_checkpoint_globals() -> list[Any]:
    """The non-tensor types this project's own checkpoints hold, for ``torch.serialization.safe_globals``.

    Checkpoints written by ``python -m src.train`` now hold plain data only. Those written before 7d4ddc6
    hold, in ``hyper_parameters``, the optimiser / scheduler factories of Hydra's ``_partial_: true``
    (``functools.partial``, or Hydra 1.3.8's subclass ``_DeferredTarget``, of the classes conf/task/*.yaml
    named, and Adam / AdamW), ``recall_ns`` as an omegaconf ``ListConfig`` (with its metadata and nodes),
    and the datamodule's negative cache as an int64 numpy array."""
    import collections
    import functools
    import typing

    import numpy as np
    import torch
    from omegaconf import nodes
    from omegaconf.base import ContainerMetadata, Metadata

    try:
        from numpy._core.multiarray import _reconstruct
    except ImportError:  # numpy < 2
        from numpy.core.multiarray import _reconstruct  # type: ignore[no-redef]
    own: list[Any] = [
        functools.partial, torch.optim.SGD, torch.optim.Adam, torch.optim.AdamW,
        torch.optim.lr_scheduler.StepLR, torch.optim.lr_scheduler.CosineAnnealingLR,
        DictConfig, ListConfig, ContainerMetadata, Metadata, nodes.AnyNode, nodes.StringNode, nodes.IntegerNode,
        nodes.FloatNode, nodes.BooleanNode, typing.Any, int, float, str, bool, dict, list, collections.defaultdict,
        np.ndarray, np.dtype, type(np.dtype(np.int64)), (_reconstruct, "numpy._core.multiarray._reconstruct"),
        (_reconstruct, "numpy.core.multiarray._reconstruct"),  # written with numpy 1.x
    ]
    try:
        from hydra._internal.target_policy import _DeferredTarget  # Hydra 1.3.8's partial
    except ImportError:
        pass
    else:
        own.append(_DeferredTarget)
    return own


def _plain_pickle_error(path: str | Path) -> Exception | None:
    """For a file the weights-only load refuses for no type (not a pickle at all: an HTML error page), the
    plain unpickler's own error (``invalid load key, '<'.``), read with no global allowed (nothing can run);
    None for a zip checkpoint or a pickle whose first object reads."""
    import pickle
    import zipfile

    class _NoGlobals(pickle.Unpickler):
        def find_class(self, module: str, name: str) -> Any:
            raise pickle.UnpicklingError(f"global {module}.{name}")

        def persistent_load(self, pid: Any) -> Any:
            raise pickle.UnpicklingError("persistent id")

    try:
        if zipfile.is_zipfile(path):
            return None
        with open(path, "rb") as f:
            _NoGlobals(f).load()
    except (pickle.UnpicklingError, EOFError, ValueError, OSError) as exc:
        return None if str(exc).startswith(("global ", "persistent id")) else exc
    return None


def load_checkpoint(path: str | Path, map_location: Any = "cpu") -> Any:
    """``torch.load`` of one of this project's checkpoints with ``weights_only=True``, allowing exactly the
    types this project's own checkpoints hold (:func:`_own_checkpoint_globals`: today's plain data, and the
    optimiser factories / omegaconf / numpy objects of checkpoints written before 7d4ddc6). A file holding
    any other type (a pickled object can run code when it is loaded) is refused with a one-line
    :class:`CheckpointRefused` (a DataError) naming the type torch reported -- unless the user opted in
    with the environment variable ``PDR_VPR_TRUST_CHECKPOINTS=1``: then (a file the user trusts) it is
    loaded with ``weights_only=False``. Otherwise raises the load's own exception (a file that is no
    checkpoint); :func:`torch_error_line` shortens it for a message."""
    import pickle

    import torch

    try:
        with torch.serialization.safe_globals(_own_checkpoint_globals()):
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:  # weights-only refusal, or not a pickle at all
        if trust_checkpoints():
            return torch.load(path, map_location=map_location, weights_only=False)
        plain = _plain_pickle_error(path)
        if plain is not None:  # not a checkpoint: the plain unpickler's words for it
            raise plain from None
        raise CheckpointRefused(path, f"{torch_error_line(exc)} (no type of this project's checkpoints); only "
                                      f"if you trust this file, set {TRUST_ENV}=1 to load it with full "
                                      f"unpickling, which can run code in it") from None


def checkpoint_info(path: str | Path, key: str = "ckpt_path") -> dict[str, Any]:
    """``{"kind": finetune|pretrain|plain, "backbone": name|None, "ckpt": the loaded dict}``."""
    import torch

    from src.utils.io import stat_path

    p = Path(path)
    st = stat_path(p, key=key)  # a name over 255 bytes, a symlink loop: one line, not a traceback
    if st is None or not stat.S_ISREG(st.st_mode):
        raise DataError(p, f"checkpoint not found ({key})")
    try:
        ckpt = load_checkpoint(p, map_location="cpu")
    except CheckpointRefused as exc:  # a type the weights-only load refuses
        raise CheckpointRefused(p, f"{key}: {exc.problem}") from None
    except Exception as exc:  # noqa: BLE001 - garbage, truncated, or not a torch file
        raise DataError(p, f"{key}: not a readable checkpoint ({type(exc).__name__}: "
                           f"{torch_error_line(exc)})") from None
    if not isinstance(ckpt, Mapping):
        raise DataError(p, f"{key}: not a checkpoint (a {type(ckpt).__name__}, expected a dict)")
    hp = ckpt.get("hyper_parameters") or {}
    if "state_dict" in ckpt and isinstance(hp, Mapping) and isinstance(hp.get("model_cfg"), Mapping) \
            and hp.get("model_cfg"):
        return {"kind": "finetune", "backbone": _name_of(hp["model_cfg"].get("backbone")), "ckpt": ckpt}
    if "state_dict" in ckpt and isinstance(hp, Mapping) and hp.get("backbone_cfg") is not None:
        return {"kind": "pretrain", "backbone": _name_of(hp.get("backbone_cfg")), "ckpt": ckpt}
    sd = ckpt.get("state_dict", ckpt)
    if isinstance(sd, Mapping) and sd and all(isinstance(v, torch.Tensor) for v in sd.values()):
        return {"kind": "plain", "backbone": None, "ckpt": ckpt}
    raise DataError(p, f"{key}: not a checkpoint of this project (keys {sorted(ckpt)[:6]})")


def _name_of(cfg: Any) -> Any:
    """A backbone config's ``name`` label (None when the config is no mapping, e.g. null)."""
    return cfg.get("name") if isinstance(cfg, Mapping) else None


_KIND_WORDS = {"finetune": "a fine-tuning checkpoint (python -m src.train)",
               "pretrain": "a pretraining checkpoint (task=pretrain)",
               "plain": "a plain state dict"}


def check_checkpoint(path: str | Path, key: str, kinds: Sequence[str], backbone: str | None = None,
                     hint: str = "") -> dict[str, Any]:
    info = checkpoint_info(path, key)
    if info["kind"] not in kinds:
        want = " or ".join(_KIND_WORDS[k].split(" (")[0] for k in kinds)
        raise DataError(path, f"{key}: {_KIND_WORDS[info['kind']]}, expected {want}{hint}")
    if backbone is not None and info["backbone"] is not None and str(info["backbone"]) != str(backbone):
        raise DataError(path, f"{key}: a checkpoint of backbone {info['backbone']!r}, but this run builds "
                              f"backbone={backbone}")
    return info
