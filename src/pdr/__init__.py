"""MDR-PDR: step detection, Weinberg step length, Madgwick MARG with magnetic disturbance rejection.

Public API::

    from src.pdr import PDRConfig, PDRResult, run_pdr, StreamingPDR, Step
    res = run_pdr(recording, PDRConfig(declination_deg=4.0))

Frames: positions in metres, x = east, y = north; headings in radians counter-clockwise from east
(``psi = pi/2 - compass_azimuth``).
"""
from pathlib import Path as _Path

from src.utils.numba_cache import drop_if_stale as _drop_if_stale

# the jitted modules of this package call each other's helpers, which numba's cache does not track
_drop_if_stale(_Path(__file__).parent, ("fastmath", "madgwick", "kernel", "hde", "smooth"))

from src.pdr.config import DEFAULT_WEINBERG_K, MDRReference, PDRConfig
from src.pdr.evaluate import evaluate_pdr, point_errors
from src.pdr.online import Step, StreamingPDR
from src.pdr.pipeline import PDRResult, run_pdr
from src.pdr.step_length import calibrate_weinberg_k, calibrate_weinberg_k_segments, weinberg_length

__all__ = ["PDRConfig", "PDRResult", "MDRReference", "run_pdr", "StreamingPDR", "Step", "evaluate_pdr",
           "point_errors", "calibrate_weinberg_k", "calibrate_weinberg_k_segments", "weinberg_length",
           "DEFAULT_WEINBERG_K"]
