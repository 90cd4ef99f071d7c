"""DataError survives worker processes; cli_errors prints a worker's DataError as one line."""
from __future__ import annotations

import pickle

import pytest

from src.utils.errors import DataError
from src.utils.runtime import cli_errors


def test_data_error_pickles_with_its_fields_and_rebuilds_from_one_argument():
    e = pickle.loads(pickle.dumps(DataError("/x/a.csv", "bad row", "t,x,y,z")))
    assert type(e) is DataError and str(e) == "/x/a.csv: bad row (expected: t,x,y,z)"
    assert (e.path, e.problem, e.expected) == ("/x/a.csv", "bad row", "t,x,y,z")
    one = DataError("the whole message")
    assert str(one) == "the whole message" and one.path is None and one.problem == "the whole message"


class _BadData:
    def __len__(self):
        return 2

    def __getitem__(self, i):
        raise DataError("/data/img3.jpg", "corrupt or unreadable image")


def test_a_data_error_in_a_dataloader_worker_is_one_line_exit_2(capsys):
    from torch.utils.data import DataLoader

    @cli_errors
    def main():
        next(iter(DataLoader(_BadData(), batch_size=1, num_workers=1)))

    with pytest.raises(SystemExit) as ex:
        main()
    assert ex.value.code == 2
    assert capsys.readouterr().err == "error: /data/img3.jpg: corrupt or unreadable image\n"


@pytest.mark.parametrize("kind", [RuntimeError, DataError])
def test_torch_s_re_raised_worker_error_prints_the_original_message(kind, capsys):
    text = ("Caught DataError in DataLoader worker process 0.\nOriginal Traceback (most recent call last):\n"
            '  File "x.py", line 1, in f\n    raise DataError(p, "bad")\n'
            "src.utils.errors.DataError: /d/a.mat: bad field\n")

    @cli_errors
    def main():
        raise kind(text)

    with pytest.raises(SystemExit) as ex:
        main()
    assert ex.value.code == 2 and capsys.readouterr().err == "error: /d/a.mat: bad field\n"


def test_other_runtime_errors_still_propagate():
    @cli_errors
    def main():
        raise RuntimeError("Caught ValueError in DataLoader worker process 0.\nValueError: x")

    with pytest.raises(RuntimeError):
        main()
