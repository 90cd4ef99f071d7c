"""Review 7 (api): PDRConfig takes numpy scalars as numbers (np.float32 0.43 was "must be > 0") and says
"must be a finite number" for what is no number (not "> 0")."""
from __future__ import annotations

import json

import numpy as np
import pytest

from src.pdr import PDRConfig


@pytest.mark.parametrize("kw", [dict(weinberg_k=np.float32(0.43)), dict(peak_threshold=np.int64(11)),
                                dict(hde=True, hde_axis_deg=np.float32(21.1)), dict(mdr_kf_gate=np.float32(3)),
                                dict(mdr_blend_nomdr=np.float32(0.5)), dict(hde_min_length_m=np.int32(20)),
                                dict(hde_window=np.int64(4)), dict(use_mdr=np.bool_(False))])
def test_numpy_scalars_are_accepted_as_python_numbers(kw):
    cfg = PDRConfig(**kw)
    for name, v in kw.items():
        got = getattr(cfg, name)
        assert type(got) in (float, int, bool) and got == pytest.approx(np.asarray(v).item())
    json.dumps(cfg.to_dict())            # the report's JSON takes it


@pytest.mark.parametrize("name, v", [("weinberg_k", "0.43"), ("mdr_kf_gate", "3"), ("hde_axis_deg", "north"),
                                     ("declination_deg", True), ("peak_threshold", None)])
def test_what_is_no_number_is_named_so(name, v):
    with pytest.raises(ValueError, match=rf"^PDRConfig\.{name} must be a finite number"):
        PDRConfig(**{name: v})


def test_numbers_out_of_range_keep_their_range_message():
    with pytest.raises(ValueError, match=r"PDRConfig\.weinberg_k must be > 0, got -0\.4"):
        PDRConfig(weinberg_k=np.float32(-0.4).item())
    with pytest.raises(ValueError, match=r"PDRConfig\.weinberg_k must be > 0"):
        PDRConfig(weinberg_k=np.float32(-0.4))
