"""Review (paths): ``data.root='~/city'`` -- the city's prepare step rendered a new city into a folder literally
named ``~`` while the split loaders read ``$HOME/city``; prepare_dataset now expands ``~`` once, in the composed
``data`` node, for every reader."""
from __future__ import annotations

from omegaconf import OmegaConf


def test_train_and_evaluate_prepare_dataset_expand_data_root(tmp_path, monkeypatch):
    from src.training.stages import prepare_dataset

    monkeypatch.setenv("HOME", str(tmp_path))
    seen = []
    monkeypatch.setattr("src.data.synthetic.prepare", lambda root, **kw: seen.append(root))
    data = OmegaConf.create({"name": "synthetic", "root": "~/city",
                             "prepare": {"_target_": "src.data.synthetic.prepare", "root": "${..root}"}})
    prepare_dataset(data)
    assert seen == [f"{tmp_path}/city"] and data.root == f"{tmp_path}/city"
