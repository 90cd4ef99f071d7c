"""benchmarks/paper_table.py on a tiny two-backbone `experiment=paper_synthetic` sweep.

The README's table command, read from README.md, runs here exactly as written (tests/test_readme_commands.py exempts it),
over ``logs/paper_synthetic/multiruns`` (its latest sweep) of a tiny two-backbone sweep of the
README's multirun (the tiny city, a few steps; the five-backbone multirun itself runs in
tests/test_readme_commands.py). The table must carry the jobs' own test
figures, the same figures when the checkpoints are evaluated again, the budget, the machine and the
paper's ranking, and a figure. Then the table's honesty on sweeps that went wrong or moved: a failed
job is named, the pretraining column is the best epoch's, a moved / copied sweep reads its own
checkpoints, the script runs from anywhere, exact ties share a place, the figure keeps its format.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, scratch_project

TINY = ["data.preset=tiny", "task.image_size=[48,64]", "pretrain_stage.task.image_size=[32,32]",
        "pretrain_stage.trainer.max_epochs=1", "trainer.max_epochs=1", "trainer.limit_train_batches=2",
        "task.module.bn_images=16", "task.netvlad_init.num_images=40", "task.netvlad_init.num_descriptors=2000",
        "callbacks.rich_progress_bar=null", "hydra.sweep.subdir=${hydra.job.num}_${backbone.name}"]
PY = ".venv/bin/python"


def _run(args: list[str], cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([str(cwd / PY), *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, tiny_city) -> Path:
    w = scratch_project(tmp_path_factory.mktemp("paper"), tiny_city, "paper_tiny_seed0")  # the experiment's own city root
    p = _run(["-m", "src.train", "-m", "experiment=paper_synthetic", "backbone=msgc,alexnet", *TINY], w)
    assert p.returncode == 0, p.stderr[-4000:]
    sweeps = sorted((w / "logs" / "paper_synthetic" / "multiruns").iterdir())
    assert len(sweeps) == 1
    return sweeps[0]


def test_table_from_a_two_backbone_sweep(sweep):
    from benchmarks.paper_table import cpu_model

    from tests.test_readme_commands import EXEMPT, entry_of, readme_commands

    w = sweep.parents[3]
    # the README's command, as written: read from the README (its EXEMPT entry points here), so that an edit
    # of the README's command is run, not a copy of it (review 10)
    cmds = [c for c in readme_commands() if entry_of(c)[0] == "benchmarks/paper_table.py"]
    assert len(cmds) == 1 and cmds[0] in EXEMPT, cmds
    script, args = entry_of(cmds[0])
    assert args[:1] == ["logs/paper_synthetic/multiruns"] and "docs/figures/recall_vs_cost.png" in args, args
    p = _run([script, *args], w)
    assert p.returncode == 0, p.stderr[-4000:]
    assert (w / "docs" / "figures" / "recall_vs_cost.png").read_bytes()[:4] == b"\x89PNG"
    assert f"latest sweep under logs/paper_synthetic/multiruns: {sweep.name}" in p.stdout
    table = json.loads((sweep / "paper_table.json").read_text())
    rows = table["rows"]
    assert sorted(r["backbone"] for r in rows) == ["alexnet", "msgc"] and table["missing_jobs"] == []
    assert "missing / failed jobs" not in p.stderr
    md = (sweep / "paper_table.md").read_text()
    assert cpu_model() in md and "1 thread(s)" in md
    assert "scene pretraining 1 epochs at 32x32" in md and "2 steps of 4 queries x (1 + 1 + 5) at 48x64" in md
    assert "MSGC-NetVLAD close to VGG16-NetVLAD" in md
    for r in rows:
        job = json.loads((sweep / r["job"] / "metrics.json").read_text())
        assert r["synthetic_test"]["recall"]["R@1"] == pytest.approx(job["metrics"]["test/R@1"])
        night = r["synthetic_test"]["by_condition"]["night"]["R@1"]
        assert night == pytest.approx(job["metrics"]["test/night/R@1"])
        assert r["global_step"] == 2 and r["params_M"] > 1.0 and r["images_per_s"] > 0
        assert len(r["train_loss_per_epoch"]) == 1  # one epoch logged, read back from TensorBoard
        assert f"| {r['global_step']} |" in md
    # ranked by R@1, each row names its place and the paper's
    r1 = [float(line.split("|")[2]) for line in md.splitlines() if line.startswith("| ") and "NetVLAD" in line]
    assert len(r1) == 2 and r1 == sorted(r1, reverse=True)
    chance = rows[0]["synthetic_test_chance"]
    assert 0 < chance["R@1"] < chance["R@5"] < chance["R@25"] < 100
    assert "| chance (random ranking) |" in md
    png = (sweep / "recall_vs_cost.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_reevaluated_checkpoints_give_the_jobs_figures(sweep, tmp_path):
    """--reevaluate reads the best checkpoints again (input_norm included): same recall as the job's test."""
    w = sweep.parents[3]
    fig = tmp_path / "fig" / "recall_vs_cost.png"
    p = _run(["benchmarks/paper_table.py", str(sweep), "--reevaluate", "--no-speed", "--figure", str(fig)], w)
    assert p.returncode == 0, p.stderr[-4000:]
    assert fig.is_file()
    for r in json.loads((sweep / "paper_table.json").read_text())["rows"]:
        job = json.loads((sweep / r["job"] / "metrics.json").read_text())
        assert "source" not in r["synthetic_test"]  # evaluated, not read
        for n in (1, 5, 10):
            assert r["synthetic_test"]["recall"][f"R@{n}"] == pytest.approx(job["metrics"][f"test/R@{n}"], abs=1e-3)


def test_not_a_sweep_is_one_line(tmp_path):
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "paper_table.py"), str(tmp_path)],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"error: {tmp_path}: no combined.json and no <job>/metrics.json here or in a sub-folder "
        "(expected: a src.train multirun directory (or the multiruns/ folder above it))"]


# --- sweeps that went wrong, moved or were copied ------------------------------------------------

# The reviewer's recipe where the pretraining stage's best epoch is not its last (8 epochs, lr 0.2,
# batch 16: val top-1 peaks at epoch 4), and a second job that fails (num_descriptors=-7).
PRE8 = [a for a in TINY if not a.startswith(("pretrain_stage.trainer.max_epochs", "task.netvlad_init.num_descriptors",
                                             "hydra.sweep.subdir"))]
PRE8 += ["pretrain_stage.trainer.max_epochs=8", "pretrain_stage.task.module.optimizer.lr=0.2",
         "pretrain_stage.task.datamodule.batch_size=16", "task.netvlad_init.num_descriptors=2000,-7",
         "hydra.sweep.subdir=${hydra.job.num}_${task.netvlad_init.num_descriptors}"]


def _table(sweep: Path, out: Path, *extra: str, cwd: Path = REPO) -> tuple[subprocess.CompletedProcess, dict, str]:
    p = _run([str(REPO / "benchmarks" / "paper_table.py"), str(sweep), "--no-speed", "--output", str(out),
              *extra], cwd)
    if p.returncode != 0:
        return p, {}, ""
    return p, json.loads((out / "paper_table.json").read_text()), (out / "paper_table.md").read_text()


def _edit(metrics: Path, **changes) -> None:
    job = json.loads(metrics.read_text())
    for k, v in changes.items():
        *path, last = k.split("__")
        d = job
        for x in path:
            d = d[x]
        if v is None:
            d.pop(last, None)
        else:
            d[last] = v
    metrics.write_text(json.dumps(job))


def _val_top1(job_dir: Path) -> list[float]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    for ev in sorted((job_dir / "pretrain").rglob("events.out.tfevents.*")):
        acc = EventAccumulator(str(ev), size_guidance={"scalars": 0})
        acc.Reload()
        if "val/top1" in acc.Tags()["scalars"]:
            return [e.value for e in acc.Scalars("val/top1")]
    return []


@pytest.fixture(scope="module")
def pre8(tmp_path_factory, tiny_city) -> dict:
    """The PRE8 sweep as src.train wrote it (job 1 failed), plus two copies of its job 0 as a sweep written
    before the best score was recorded: one with the stage's last.ckpt, one without. The table of it."""
    w = scratch_project(tmp_path_factory.mktemp("pre8"), tiny_city, "paper_tiny_seed0")
    p = _run(["-m", "src.train", "-m", "experiment=paper_synthetic", "backbone=msgc", *PRE8], w)
    assert p.returncode != 0 and "num_descriptors=-7: expected" in p.stdout + p.stderr, p.stderr[-4000:]  # job 1 fails
    (orig,) = (w / "logs" / "paper_synthetic" / "multiruns").iterdir()
    sweep = tmp_path_factory.mktemp("pre8_copy") / "sweep"
    shutil.copytree(orig, sweep)
    for name in ("7_old", "8_old_no_last"):  # old metrics.json: no best_model_score / monitor
        shutil.copytree(sweep / "0_2000", sweep / name)
        _edit(sweep / name / "metrics.json", pretrain__best_model_score=None, pretrain__monitor=None)
    (sweep / "8_old_no_last" / "pretrain" / "checkpoints" / "last.ckpt").unlink()
    out = sweep.parent / "table"
    p, table, md = _table(sweep, out)
    assert p.returncode == 0, p.stderr[-4000:]
    return {"orig": orig, "sweep": sweep, "proc": p, "table": table, "md": md}


def test_a_failed_or_unfinished_job_is_named(pre8, sweep, tmp_path):
    """Bug 1: the failed job (no folder, listed by multirun.yaml), a job without metrics.json and one
    without a best checkpoint are named on stderr and in the table, not dropped without a word."""
    line = "job #1 (task.netvlad_init.num_descriptors=-7): no job folder"
    assert line in pre8["proc"].stderr
    assert any(m.startswith(line) for m in pre8["table"]["missing_jobs"])
    assert "missing / failed jobs" in pre8["md"] and line in pre8["md"]
    # a sweep with combined.json: one job unfinished (no metrics.json), the other without a best checkpoint
    cp = tmp_path / "sweep"
    shutil.copytree(sweep, cp, ignore=shutil.ignore_patterns("*.ckpt", "tensorboard"))
    (cp / "1_alexnet" / "metrics.json").unlink()
    _edit(cp / "0_msgc" / "metrics.json", best_checkpoint=None)
    p, _, _ = _table(cp, tmp_path / "out")
    assert p.returncode == 2
    assert "1_alexnet: no metrics.json" in p.stderr and "0_msgc: no best checkpoint" in p.stderr


def test_scene_top1_is_the_best_epochs(pre8):
    """Bug 2: fine-tuning starts from the pretraining stage's best checkpoint, so its column is the best
    epoch's val top-1 (recorded by src.train now; read from the stage's checkpoint state for older sweeps;
    else the last epoch's, said so)."""
    vals = _val_top1(pre8["orig"] / "0_2000")
    best, last = max(vals), vals[-1]
    assert len(vals) == 8 and best > last + 1e-6  # the recipe: best != last
    job = json.loads((pre8["orig"] / "0_2000" / "metrics.json").read_text())
    assert job["pretrain"]["monitor"] == "val/top1"
    assert job["pretrain"]["best_model_score"] == pytest.approx(best, abs=1e-6)
    rows = {r["job"]: r for r in pre8["table"]["rows"]}
    assert sorted(rows) == ["0_2000", "7_old", "8_old_no_last"]
    for j in ("0_2000", "7_old"):
        assert rows[j]["pretrain_val_top1"] == pytest.approx(best, abs=1e-6)
        assert rows[j]["pretrain_val_top1_of"] == "best epoch"
    assert rows["8_old_no_last"]["pretrain_val_top1"] == pytest.approx(last, abs=1e-6)
    assert rows["8_old_no_last"]["pretrain_val_top1_of"] == "last epoch"
    cells = [line.split(" | ")[14] for line in pre8["md"].splitlines() if line.startswith("| MSGC")]
    assert sorted(cells) == sorted([f"{100 * best:.1f}"] * 2 + [f"{100 * last:.1f} (last epoch: no best score recorded)"])


def test_moved_or_copied_sweep_reads_its_own_checkpoints(sweep, tmp_path):
    """Bug 3: a moved sweep (its recorded paths gone) works; a copy reads its own checkpoints, and one
    missing from it is an error naming the job, not the original's checkpoint read silently."""
    moved = tmp_path / "moved"
    shutil.copytree(sweep, moved, ignore=shutil.ignore_patterns("paper_table.*", "recall_vs_cost.png"))
    old = "/nonexistent/old_place/sweep"
    for j in ("0_msgc", "1_alexnet"):
        job = json.loads((moved / j / "metrics.json").read_text())
        _edit(moved / j / "metrics.json", output_dir=f"{old}/{j}",
              best_checkpoint=job["best_checkpoint"].replace(job["output_dir"], f"{old}/{j}"))
    p, table, _ = _table(moved, tmp_path / "out_moved")
    assert p.returncode == 0, p.stderr[-4000:]
    for r in table["rows"]:
        job = json.loads((sweep / r["job"] / "metrics.json").read_text())
        assert r["synthetic_test"]["recall"]["R@1"] == pytest.approx(job["metrics"]["test/R@1"])
    copy = tmp_path / "copy"
    shutil.copytree(sweep, copy)
    best = Path(json.loads((copy / "0_msgc" / "metrics.json").read_text())["best_checkpoint"])
    assert best.is_file()  # the original's is still there
    (copy / "0_msgc" / "checkpoints" / best.name).unlink()
    p, _, _ = _table(copy, tmp_path / "out_copy")
    assert p.returncode == 2
    assert f"job 0_msgc: its best checkpoint is missing (recorded as {best})" in p.stderr


def test_runs_from_anywhere_with_relative_paths(sweep, tmp_path):
    """Bugs 4 and 5: run from another folder with relative paths, the real evaluation's JSON lands where
    the table reads it (src.evaluate runs in the repository), and the synthetic city is the one the jobs
    recorded (data_root), not the one the config resolves to under this folder (a different city here)."""
    from src.data.dbstruct import DbStruct, save_dbstruct
    from src.data.synthetic import prepare
    from tests.data._vpr_files import write_image

    from benchmarks.paper_table import chance_recall, synthetic_test_source
    from omegaconf import OmegaConf

    decoy = tmp_path / "data" / "synthetic" / "paper_tiny_seed0"  # what ${cwd:} resolves to here
    prepare(root=decoy, preset="tiny", seed=1)
    pitts = tmp_path / "pitts"
    db = [f"000/{p:06d}_pitch1_yaw{y}.jpg" for p in (0, 12) for y in (1, 2)]
    q = [f"000/{p:06d}_pitch1_yaw1.jpg" for p in (5, 7)]
    utm_db = np.repeat([[585000.0, 4477000.0], [585100.0, 4477050.0]], 2, axis=0)
    save_dbstruct(DbStruct("test", db, utm_db, q, utm_db[[0, 2]] + 3.0, 25.0, 625.0, 100.0),
                  pitts / "datasets" / "pitts30k_test.mat")
    for i, n in enumerate(db):
        write_image(pitts / n, i)
    for i, n in enumerate(q):
        write_image(pitts / "queries_real" / n, 100 + i)
    shutil.copytree(sweep, tmp_path / "sweep", ignore=shutil.ignore_patterns("paper_table.*", "*.png", "1_alexnet"))
    (tmp_path / "sweep" / "multirun.yaml").unlink()  # one job only: not "missing" here
    (tmp_path / ".venv").symlink_to(REPO / ".venv")
    repo_runs = REPO / "logs" / "eval" / "runs"
    before = set(repo_runs.iterdir()) if repo_runs.is_dir() else set()
    p = _run([str(REPO / "benchmarks" / "paper_table.py"), "sweep", "--no-speed", "--reevaluate",
              "--pitts-root", "pitts", "--output", "out"], tmp_path)
    assert p.returncode == 0, p.stderr[-4000:]
    assert (tmp_path / "out" / "0_msgc_pitts30k.json").is_file()
    # the evaluation's Hydra run folder lies beside its JSON, not in the repository's logs/
    assert (tmp_path / "out" / "eval_runs" / "0_msgc_pitts30k" / ".hydra" / "config.yaml").is_file()
    assert (set(repo_runs.iterdir()) if repo_runs.is_dir() else set()) == before
    (row,) = json.loads((tmp_path / "out" / "paper_table.json").read_text())["rows"]
    assert row["pitts30k"]["num_queries"] == 2
    job = json.loads((sweep / "0_msgc" / "metrics.json").read_text())
    for n in (1, 5):
        assert row["synthetic_test"]["recall"][f"R@{n}"] == pytest.approx(job["metrics"][f"test/R@{n}"], abs=1e-3)
    cfg = OmegaConf.load(sweep / "0_msgc" / ".hydra" / "config.yaml")
    OmegaConf.update(cfg, "data.root", job["data_root"])
    assert row["synthetic_test_chance"] == pytest.approx(chance_recall(synthetic_test_source(cfg)))
    OmegaConf.update(cfg, "data.root", str(decoy))
    assert row["synthetic_test_chance"] != pytest.approx(chance_recall(synthetic_test_source(cfg)))


def _row(b: str, r1: float, r5: float) -> dict:
    return {"job": b, "backbone": b, "params_M": 1.0, "macs_224_M": {"msgc": 100.0, "alexnet": 600.0}.get(b, 150.0),
            "synthetic_test": {"recall": {"R@1": r1, "R@5": r5, "R@10": 50.0, "R@20": 60.0, "R@25": 70.0}}}


def test_exact_ties_share_a_place():
    """Bug 6: the same R@1 and R@5 is the same place (competition ranking), whatever the job order."""
    from benchmarks.paper_table import markdown, places

    rows = [_row("alexnet", 10.0, 30.0), _row("msgc", 10.0, 30.0), _row("ghostnet", 5.0, 20.0),
            _row("vgg16", 10.0, 40.0)]
    assert places(rows) == ["1", "2=", "2=", "4"]
    assert markdown(rows) == markdown(rows[::-1]) == markdown([rows[1], rows[3], rows[0], rows[2]])
    got = {line.split(" | ")[0][2:]: line.split(" | ")[12] for line in markdown(rows).splitlines()[2:]}
    assert got == {"VGG16-NetVLAD": "1", "AlexNet-NetVLAD": "2=", "MSGC-NetVLAD": "2=", "GhostNet-NetVLAD": "4"}


@pytest.mark.parametrize("name, magic", [("f.svg", b"<?xml"), ("f.pdf", b"%PDF"), ("f.png", b"\x89PNG"),
                                         ("f", b"\x89PNG")])
def test_figure_is_written_in_its_suffix_format(tmp_path, name, magic):
    """Bug 7: --figure x.svg / x.pdf is an SVG / a PDF, not PNG bytes under that name."""
    from benchmarks.paper_table import figure

    figure([_row("msgc", 10.0, 30.0), _row("alexnet", 5.0, 20.0)], tmp_path / name)
    assert (tmp_path / name).read_bytes()[:len(magic)] == magic
    assert sorted(x.name for x in tmp_path.iterdir()) == [name]  # no temporary left


def test_unknown_figure_format_is_refused_first(tmp_path):
    p = _run([str(REPO / "benchmarks" / "paper_table.py"), str(tmp_path), "--figure", "x.txt"], REPO)
    assert p.returncode == 2 and "unknown figure format 'txt'" in p.stderr


# --- one-line errors, the chance level, real evaluations that fail -------------------------------

def test_a_sweep_with_only_combined_json_is_one_line(tmp_path):
    """The job folders are gone: the table cannot be rebuilt from combined.json (no .hydra/config.yaml)."""
    (tmp_path / "combined.json").write_text(json.dumps([{"job": "0_msgc", "backbone": "msgc",
                                                          "best_checkpoint": "/nowhere/best.ckpt"}]))
    p = _run([str(REPO / "benchmarks" / "paper_table.py"), str(tmp_path), "--no-speed"], REPO)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"error: {tmp_path}: job folders missing; combined.json alone cannot rebuild the table"]


def test_a_job_folder_is_one_line(tmp_path):
    """One job folder (its pretrain/metrics.json looks like a job of a sweep) -> its parent is asked for."""
    job = tmp_path / "0_backbone=msgc"
    (job / ".hydra").mkdir(parents=True)
    (job / "pretrain").mkdir()
    (job / ".hydra" / "config.yaml").write_text("backbone: {name: msgc}\n")
    (job / "metrics.json").write_text(json.dumps({"backbone": "msgc", "best_checkpoint": str(job / "best.ckpt")}))
    (job / "pretrain" / "metrics.json").write_text(json.dumps({"best_checkpoint": str(job / "pretrain/best.ckpt")}))
    p = _run([str(REPO / "benchmarks" / "paper_table.py"), str(job), "--no-speed"], REPO)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [f"error: {job}: this is a job folder; pass its parent (the sweep)"]


@pytest.mark.parametrize("threads", ["0", "-1"])
def test_threads_must_be_positive(tmp_path, threads):
    (tmp_path / "0_msgc").mkdir()
    (tmp_path / "0_msgc" / "metrics.json").write_text(json.dumps({"backbone": "msgc"}))
    p = _run([str(REPO / "benchmarks" / "paper_table.py"), str(tmp_path), "--threads", threads], REPO)
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].endswith(
        f"error: --threads must be >= 1, got {threads}")


def test_chance_counts_the_queries_without_a_positive_as_misses():
    """As Recall@N does: 5 of 10 queries with 1 positive among 20 images -> R@1 2.5 %, R@5 12.5 %."""
    from benchmarks.paper_table import chance_recall
    from src.data.sources import PlaceSource

    db = np.c_[np.arange(20) * 100.0, np.zeros(20)]
    q = np.r_[db[:5] + 1.0, db[:5] + [0.0, 5000.0]]
    src = PlaceSource("fake", [f"d{i}" for i in range(20)], [f"q{i}" for i in range(10)], db, q, 25.0)
    assert chance_recall(src, ns=(1, 5)) == pytest.approx({"R@1": 2.5, "R@5": 12.5})


def test_figure_shows_a_chance_level_above_the_models(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from benchmarks.paper_table import figure

    figs = []
    monkeypatch.setattr(plt, "close", figs.append)  # keep the figure to read its axes
    rows = [_row("msgc", 6.0, 20.0), _row("alexnet", 4.0, 15.0)]
    rows[0]["synthetic_test_chance"] = {"R@1": 8.0, "R@5": 35.0}
    figure(rows, tmp_path / "f.png")
    for ax, chance in zip(figs[0].axes, (8.0, 35.0)):
        assert ax.get_ylim()[1] > chance


def test_a_failed_real_evaluation_is_a_warning_and_a_note(tmp_path):
    """src.evaluate stops with its one-line error: warned, the row has no real figures, the table says so."""
    from benchmarks.paper_table import real_eval, real_tables

    (tmp_path / "pitts" / "datasets").mkdir(parents=True)
    (tmp_path / "pitts" / "datasets" / "pitts30k_test.mat").write_bytes(b"not a mat file")
    (tmp_path / "best.ckpt").write_bytes(b"not a checkpoint")
    res = real_eval(str(tmp_path / "best.ckpt"), "pitts30k", str(tmp_path / "pitts"), tmp_path / "o.json", "1_x")
    assert set(res) == {"failed"} and "exit 2" in res["failed"]
    ok = {**_row("msgc", 10.0, 30.0), "pitts30k": _row("msgc", 10.0, 30.0)["synthetic_test"]}
    md = real_tables([ok, {**_row("alexnet", 5.0, 20.0), "job": "1_x", "pitts30k": res}])
    assert md.count("| MSGC-NetVLAD |") == 1 and "AlexNet" not in md
    assert "pitts30k: **evaluation failed** for 1_x" in md
