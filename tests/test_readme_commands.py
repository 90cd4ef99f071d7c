"""Every command in the README's ``bash`` blocks runs exactly as written (small overrides appended).

The README is parsed at test time: each ``python -m src.X ...`` / ``.venv/bin/python script.py ...``
line becomes one test case, run in its own process from a scratch working directory (with
``.venv`` and ``benchmarks/`` linked into it) so that ``data/``, ``logs/`` and outputs land there.
Only these substitutions are made, nothing the README says is removed or replaced:

* placeholders (``<ckpt>``, ``<pretrain ckpt>``, ``logs/train/runs/<run>/checkpoints/last.ckpt``)
  become checkpoints trained once per session on the tiny city (:func:`checkpoints`);
* dataset roots such as ``/data/pitts`` become tiny fixtures in the real on-disk layouts, and
  ``path/to/<file>`` a real recording of the same name under ``../shared/data`` (skipped when
  that folder is absent, like every test that reads it);
* the overrides of :data:`OVERRIDES` are appended (later overrides win, in Hydra and argparse).

A command of a module that :data:`OVERRIDES` does not know fails the test, so a new README
command cannot go untested.

Speed: importing torch + Lightning + Hydra costs ~7 s per process on 2 cores, so by default each
command runs in a process forked from a fork server that has imported them once (a real child
process: own exit code, stdout/stderr, cwd, ``sys.argv`` as ``python -m`` sets it). The multirun
command (and those marked ``@subprocess``) run through a plain ``subprocess`` of the README's
interpreter, and
``README_TEST_SUBPROCESS=1`` runs every command that way.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO, SHARED, scratch_project

README = REPO / "README.md"

# ------------------------------------------------------------------------------------------------
# HOW TO EXTEND: add one entry per README command family.  Key: the module after `-m` (or the
# script path after the interpreter), optionally followed by words that must also appear in the
# command (e.g. "src.train data=pitts30k"); the entry with the most matching words wins, alone.
# Value: the overrides appended to the command so that it runs in seconds (e.g. `data.preset=tiny`,
# `walk=short`), never ones that contradict what the README shows.  Put "@slow" in the list to mark
# the case `@pytest.mark.slow` (runs with `make test-slow`); "@subprocess" to run it as a plain
# subprocess (DataLoader worker processes hang in a fork of the fork server); "@shared" marks a
# command that reads ../shared/data (skipped when absent).
# ------------------------------------------------------------------------------------------------
_TRAIN_SMALL = ["debug=fast_dev_run", "task.image_size=[48,64]", "task.module.bn_images=16",
                "task.datamodule.eval_batch_size=64"]
OVERRIDES: dict[str, list[str]] = {
    "src.train": ["data.preset=tiny", *_TRAIN_SMALL],
    # no GPU on the test machine: the gpu trainer composes, then runs on the CPU in fp32
    "src.train trainer=gpu": ["data.preset=tiny", *_TRAIN_SMALL, "trainer.accelerator=cpu",
                              "trainer.precision=32-true", "@subprocess"],
    # four CPU processes (gloo); SyncBatchNorm is switched off on CPU by src.train itself
    "src.train trainer=ddp": ["data.preset=tiny", *_TRAIN_SMALL, "trainer.accelerator=cpu", "@slow"],
    "src.train -m": ["data.preset=tiny", "debug=fast_dev_run", "@subprocess"],
    # the five-backbone comparison: both stages, a few steps each (short job folder names: the overrides
    # would exceed the file-name limit in the default one; pretraining at the experiment's 64x64 --
    # GhostNet pretrained one epoch at 32x32 gave non-finite features to the k-means init)
    "src.train -m experiment=paper_synthetic": ["data.preset=tiny", "task.image_size=[48,64]",
                                                "pretrain_stage.trainer.max_epochs=1", "trainer.max_epochs=1",
                                                "trainer.limit_train_batches=2", "task.module.bn_images=16",
                                                "task.netvlad_init.num_images=40",
                                                "hydra.sweep.subdir=${hydra.job.num}_${backbone.name}",
                                                "@subprocess"],
    "src.train ckpt_path": ["data.preset=tiny", "task.image_size=[48,64]", "task.module.bn_images=16",
                            "trainer.max_epochs=2", "trainer.limit_train_batches=1", "test=false"],
    "src.train task=pretrain": ["data.preset=tiny", "debug=fast_dev_run", "task.image_size=[32,32]"],
    "src.train task=pretrain data=places365": ["debug=fast_dev_run", "task.image_size=[32,32]"],
    "src.train data=pitts30k": [*_TRAIN_SMALL],
    "src.evaluate": ["data.preset=tiny", "image_size=[48,64]"],
    "src.evaluate data=pitts30k": ["image_size=[48,64]"],
    "src.evaluate data=tokyo247": ["image_size=[48,64]"],
    "src.complexity": ["input_size=[64,64]"],
    "src.export": ["image_size=[48,64]"],
    "src.bench": ["speed.models=[msgc]", "speed.sizes=[[48,64]]", "speed.batches=[1]", "speed.formats=[nchw]",
                  "speed.dtypes=[fp32]", "speed.repeats=1", "speed.min_time=0.01"],
    "src.pdr": ["@shared"],
    # the nested leave-one-route-out of the Measured section, on the shared IPIN logs (~20 s)
    "src.pdr.crossval": [f"folder={SHARED / 'data/imu/ipin2023/more'}", "@shared"],
    # L: the simulated city walk; walk=short is the test-size walk
    "src.localize p=0.7": ["@shared"],
    "src.localize recording=path/to/ipin2023": ["seeds=1", "ps=[0.7]", "oracle=false", "compare_white=false", "@shared"],
    "src.localize": ["walk=short", "walks=1", "data.preset=tiny"],
    "src.localize -m": ["walk=short", "walks=1", "data.preset=tiny", "@subprocess"],
    "src.localize candidates=measured": ["seeds=2", "data.preset=tiny", "vpr.image_size=[48,64]", "@shared"],
    # all knobs of the tiny preset: the small preset's code path on a city the size of `tiny`
    "src.data.synthetic": ["grid_rows=1", "train_cols=2", "val_cols=1", "test_cols=1", "block_min=40.0",
                           "block_max=50.0", "image_width=64", "image_height=48", "db_spacing=20.0",
                           "queries_train=20", "queries_val=12", "queries_test=12", "places_size=32",
                           "places_train_per_class=3", "places_val_per_class=1", "n_landmarks=1",
                           "progress=false"],
    "benchmarks/bench_render.py": ["--repeats", "1", "--poses", "2", "--preset", "tiny"],
    "benchmarks/bench_retrieval.py": ["--repeats", "1", "--dim", "8", "--scales", "tokyo247", "--backends", "torch",
                                      "--skip-gt"],
    "benchmarks/bench_pdr.py": ["--samples", "20000", "--no-real"],  # its one-sample-push timing needs 20,000
    "benchmarks/bench_fusion.py": ["--steps", "200"],
}

# Commands the test does not run, each with the reason.
EXEMPT: dict[str, str] = {
    # the two set-up commands install the venv and run the whole suite (this test included): CI
    # runs `make test` itself (.ci/run) and `make demo` is the 10-minute demo, measured in the README
    "make demo": "set-up command (installs .venv, 10 min demo); CI runs make test",
    "make test": "set-up command (runs this test suite); CI runs it via .ci/run",
    # a long-running server that never exits on its own; nothing to check by running it
    "tensorboard --logdir logs": "interactive server (never exits)",
    # "Your own data": need the constructed my_walk/ example (photos with EXIF times, geotagged
    # database, checkpoint); run as written by tests/localization/test_recorded.py::test_readme_commands_run_as_written
    ".venv/bin/python -m src.retrieve database=my_walk/database queries=my_walk/photos ckpt_path=my_walk/model.ckpt "
    "k=25": "run as written by tests/localization/test_recorded.py (constructed my_walk/ example)",
    ".venv/bin/python -m src.localize recording=path/to/aymdi-loop photos=my_walk/photos database=my_walk/database "
    "ckpt_path=my_walk/model.ckpt recorded.recording_start=2024-05-01T10:00:00 pdr.declination_deg=-32.7":
        "run as written by tests/localization/test_recorded.py (constructed my_walk/ example)",
    # needs a finished paper_synthetic sweep under logs/: run as written on a tiny one by tests/test_paper_table.py
    ".venv/bin/python benchmarks/paper_table.py logs/paper_synthetic/multiruns --figure docs/figures/recall_vs_cost.png":
        "run as written by tests/test_paper_table.py (on a tiny two-backbone sweep)",
}

# Dataset roots and example paths of the README -> fixtures (see the `fixtures` fixture).
ROOTS = {"/data/pitts": "pitts", "/data/tokyo247": "tokyo247", "/data/places365": "places365"}


# ---------------------------------------------------------------------------------- parsing ----

def readme_commands(text: str | None = None) -> list[str]:
    """The command lines of the README's ```bash blocks (comments stripped, duplicates once)."""
    text = README.read_text(encoding="utf-8") if text is None else text
    out: list[str] = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split(" #", 1)[0].strip()  # the README's inline comments follow " #"
            if line and not line.startswith("#") and line not in out:
                out.append(line)
    return out


def entry_of(cmd: str) -> tuple[str, list[str]]:
    """``(module or script, arguments)`` of a ``python -m X`` / ``python script.py`` command."""
    words = cmd.split()
    if not words or not re.fullmatch(r"(\.venv/bin/)?python(3(\.\d+)?)?", words[0]):
        return "", words
    if len(words) > 2 and words[1] == "-m":
        return words[2], words[3:]
    return (words[1], words[2:]) if len(words) > 1 else ("", words)


def overrides_for(cmd: str) -> list[str]:
    """The :data:`OVERRIDES` entry that fits ``cmd`` best; a clear failure when none does."""
    entry, args = entry_of(cmd)
    best, score = None, -1
    for key, extra in OVERRIDES.items():
        mod, *words = key.split()
        if mod != entry:
            continue
        if all(any(_word_matches(a, w) for a in args) for w in words) and len(words) > score:
            best, score = extra, len(words)
    if best is None:
        pytest.fail(f"README command not covered by tests/test_readme_commands.py: {cmd!r}\n"
                    f"add an entry for {entry or cmd.split()[0]!r} to OVERRIDES (small overrides that make it run "
                    "in seconds) or, for a command that cannot run in a test, to EXEMPT with the reason")
    return list(best)


def _word_matches(arg: str, word: str) -> bool:
    return arg == word or arg.startswith(word + "=") or arg.startswith(word + ".")


# --------------------------------------------------------------------------------- fixtures ----

@pytest.fixture(scope="session")
def workdir(tmp_path_factory, tiny_city) -> Path:
    """A scratch project root: .venv and benchmarks/ linked, the tiny city already in data/."""
    return scratch_project(tmp_path_factory.mktemp("readme"), tiny_city)


@pytest.fixture(scope="session")
def checkpoints(workdir, tiny_city) -> dict[str, str]:
    """One fine-tuning run (best + last checkpoint) and one pretraining run, on the tiny city."""
    from omegaconf import open_dict

    from src.train import train
    from tests.conftest import compose_cfg

    def _run(sub: str, extra: list[str]) -> dict:
        cfg = compose_cfg("train", ["data.preset=tiny", "callbacks.rich_progress_bar=null",
                                    "callbacks.model_summary=null", "logger=csv", "test=false", *extra],
                          workdir / "fixture" / sub)
        with open_dict(cfg):
            cfg.data.root = str(tiny_city)
        return train(cfg)

    fine = _run("finetune", ["task.image_size=[48,64]", "task.netvlad_init.num_descriptors=2000",
                             "task.netvlad_init.num_images=40", "task.module.bn_images=16",
                             "trainer.max_epochs=1", "trainer.limit_train_batches=2"])
    pre = _run("pretrain", ["task=pretrain", "task.image_size=[32,32]", "trainer.max_epochs=1"])
    last = Path(fine["output_dir"]) / "checkpoints" / "last.ckpt"
    assert fine["best_checkpoint"] and last.is_file() and pre["best_checkpoint"]
    # the README's resume command continues a copy of the run: resuming keeps writing into the run's own
    # checkpoints/ and, as save_top_k=1 should, replaces its best checkpoint, which the other commands read
    import shutil

    resume = workdir / "fixture" / "finetune_resume"
    shutil.copytree(fine["output_dir"], resume)
    return {"ckpt": fine["best_checkpoint"], "last": str(resume / "checkpoints" / "last.ckpt"),
            "pretrain": pre["best_checkpoint"]}


@pytest.fixture(scope="session")
def fixtures(workdir, tiny_city) -> dict[str, Path]:
    """Tiny datasets in the real layouts: Pitts30k (the tiny city renamed), Tokyo 24/7, Places365."""
    import numpy as np

    from src.data.dbstruct import DbStruct, save_dbstruct
    from tests.data._vpr_files import write_image

    pitts = workdir / "fixture" / "pitts"
    (pitts / "datasets").mkdir(parents=True)
    for entry in tiny_city.iterdir():
        if entry.name != "datasets":
            (pitts / entry.name).symlink_to(entry)
    for split in ("train", "val", "test"):
        shutil.copy(tiny_city / "datasets" / f"synthetic_{split}.mat", pitts / "datasets" / f"pitts30k_{split}.mat")

    tokyo = workdir / "fixture" / "tokyo247"
    panos = ["JHVdmPpMNQcjBfR7qsWEtA", "2XZoVaRk01qixrztwJWsEA", "EcV18sLmtizZ6g87b26hvQ"]
    pos = [(381418.231, 3946450.428), (381418.302, 3946224.781), (381418.317, 3946898.392)]
    db_names, utm_db = [], []
    for (e, n), pano in zip(pos, panos):
        for yaw in range(0, 360, 30):
            db_names.append(f"03814/{e:.3f}_{n:.3f}/{pano}_012_{yaw:03d}.jpg")
            utm_db.append((e, n))
    q_names = [f"247query_v3/{i:05d}.jpg" for i in (10, 11, 12, 13, 14, 15)]
    utm_q = [pos[0]] * 3 + [pos[2]] * 3
    save_dbstruct(DbStruct("test", db_names, np.array(utm_db), q_names, np.array(utm_q), 25.0, 625.0, 100.0),
                  tokyo / "datasets" / "tokyo247.mat")
    for i, name in enumerate(db_names):
        write_image((tokyo / name).with_suffix(".png"), i, hw=(48, 64))
    for i, name in enumerate(q_names):
        write_image(tokyo / "query" / name, 500 + i, hw=(96, 72))
    return {"pitts": pitts, "tokyo247": tokyo, "places365": tiny_city / "places365"}


def substitute(cmd: str, ckpts: dict[str, str], roots: dict[str, Path]) -> str:
    """Placeholders and example paths of ``cmd`` -> the session's fixtures."""
    cmd = re.sub(r"[^\s=]*<run>\S*", ckpts["last"], cmd)
    cmd = cmd.replace("<pretrain ckpt>", ckpts["pretrain"]).replace("<ckpt>", ckpts["ckpt"])
    if "<" in cmd:
        pytest.fail(f"README command with an unknown placeholder (add it to substitute()): {cmd!r}")
    for readme_root, key in ROOTS.items():
        cmd = re.sub(rf"(?<==){re.escape(readme_root)}(?=\s|$)", str(roots[key]), cmd)
    for example in re.findall(r"path/to/(\S+)", cmd):
        found = sorted(SHARED.glob(f"data/**/{example}")) if SHARED.is_dir() else []
        if not found:
            pytest.skip(f"{example} is not under ../shared/data")
        cmd = cmd.replace(f"path/to/{example}", str(found[0]))
    return cmd


# ---------------------------------------------------------------------------------- running ----

def _child(entry: str, args: list[str], cwd: str, out: str, err: str) -> None:  # runs in the fork
    import runpy
    import warnings

    os.chdir(cwd)
    for fd, path in ((1, out), (2, err)):
        f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(f, fd)
        os.close(f)
    sys.stdout = open(1, "w", buffering=1, closefd=False)
    sys.stderr = open(2, "w", buffering=1, closefd=False)
    warnings.filterwarnings("ignore", message=".*found in sys.modules.*", category=RuntimeWarning)
    code = 0
    try:
        sys.argv = [entry, *args]
        if entry.endswith(".py"):
            runpy.run_path(entry, run_name="__main__")
        else:
            runpy.run_module(entry, run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if not isinstance(exc.code, (int, type(None))):
            print(exc.code, file=sys.stderr)
    except BaseException:  # noqa: BLE001 - report like the interpreter would
        import traceback

        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


_CTX = None


def _forkserver():
    global _CTX
    if _CTX is None:
        _CTX = mp.get_context("forkserver")
        _CTX.set_forkserver_preload(["torch", "lightning", "hydra", "src.train", "src.evaluate",
                                     "src.retrieval.evaluation"])
    return _CTX


def run_command(cmd: str, cwd: Path, timeout: float, subprocess_only: bool = False) -> tuple[int, str, str]:
    words = shlex.split(cmd)
    interpreter = cwd / words[0] if "/" in words[0] else Path(shutil.which(words[0]) or words[0])
    same_python = Path(os.path.realpath(interpreter)) == Path(os.path.realpath(sys.executable))
    if subprocess_only or not same_python or os.environ.get("README_TEST_SUBPROCESS") == "1":
        p = subprocess.run(words, cwd=cwd, capture_output=True, text=True, timeout=timeout)
        return p.returncode, p.stdout, p.stderr
    entry, args = (words[2], words[3:]) if words[1] == "-m" else (words[1], words[2:])
    logs = cwd / ".readme_test"
    logs.mkdir(exist_ok=True)
    n = len(list(logs.glob("*.out")))
    out, err = logs / f"{n}.out", logs / f"{n}.err"
    proc = _forkserver().Process(target=_child, args=(entry, args, str(cwd), str(out), str(err)))
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        proc.join()
        pytest.fail(f"timed out after {timeout} s: {cmd}")
    return proc.exitcode, out.read_text(errors="replace"), err.read_text(errors="replace")


# ------------------------------------------------------------------------------------ tests ----

def _params():
    out = []
    for cmd in readme_commands():
        if cmd in EXEMPT:
            continue
        marks = [pytest.mark.slow] if "@slow" in _safe_overrides(cmd) else []
        out.append(pytest.param(cmd, id=cmd.replace(".venv/bin/python ", "")[:90], marks=marks))
    return out


def _safe_overrides(cmd: str) -> list[str]:
    try:
        return overrides_for(cmd)
    except BaseException:  # noqa: BLE001 - an uncovered command fails in its own test case
        return []


@pytest.mark.parametrize("cmd", _params())
def test_readme_command_runs_as_written(cmd, workdir, checkpoints, fixtures):
    extra = overrides_for(cmd)
    flags = {e for e in extra if e.startswith("@")}
    extra = [e for e in extra if not e.startswith("@")]
    if "@shared" in flags and not (SHARED / "data").is_dir():
        pytest.skip("reads ../shared/data, which is absent")
    full = substitute(cmd, checkpoints, fixtures) + "".join(f" {shlex.quote(e)}" for e in extra)
    is_multirun = " -m " in f" {' '.join(entry_of(cmd)[1])} "
    rc, out, err = run_command(full, workdir, timeout=900,
                               subprocess_only="@subprocess" in flags)
    assert rc == 0, f"{full}\nexit {rc}\n--- stdout (tail)\n{out[-2000:]}\n--- stderr (tail)\n{err[-4000:]}"
    assert "Traceback (most recent call last)" not in err, err[-4000:]
    if is_multirun:
        sweeps = sorted((workdir / "logs").glob("*/multiruns/*/combined.md"), key=os.path.getmtime)
        assert sweeps, "the multirun wrote no combined.md"
        sweep = sweeps[-1].parent
        jobs = [p for p in sweep.iterdir() if p.is_dir()]
        n_values = max(len(a.split("=", 1)[1].split(",")) for a in entry_of(cmd)[1] if "=" in a)
        assert len(jobs) == n_values, sorted(p.name for p in jobs)
        assert all((j / "metrics.json").is_file() or (j / "localize.json").is_file() for j in jobs)
        table = sweeps[-1].read_text()
        assert all(j.name in table for j in jobs)


def test_every_readme_command_is_covered_or_exempt():
    """The table check on its own: a README command of an unknown module fails with its name."""
    missing = []
    for cmd in readme_commands():
        if cmd in EXEMPT:
            continue
        entry, _ = entry_of(cmd)
        if not any(k.split()[0] == entry for k in OVERRIDES):
            missing.append(cmd)
    assert not missing, ("README commands not covered by tests/test_readme_commands.py (add them to OVERRIDES "
                         f"or EXEMPT): {missing}")
    assert all(e in readme_commands() for e in EXEMPT), "EXEMPT lists a command the README no longer has"


def test_the_table_rejects_an_unknown_command():
    text = "```bash\n.venv/bin/python -m src.nonexistent foo=1   # new\nmake demo\n```\n"
    cmds = readme_commands(text)
    assert cmds == [".venv/bin/python -m src.nonexistent foo=1", "make demo"]
    with pytest.raises(pytest.fail.Exception, match="src.nonexistent"):
        overrides_for(cmds[0])
    assert "trainer.precision=32-true" in overrides_for(
        ".venv/bin/python -m src.train trainer=gpu task.datamodule.num_workers=8")
    assert "data.preset=tiny" not in overrides_for(".venv/bin/python -m src.evaluate ckpt_path=x data=pitts30k")
