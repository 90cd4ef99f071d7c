"""pdr-vpr: visual-inertial pedestrian localization (MSGC-NetVLAD, MDR-PDR, GES Kalman fusion)."""
import logging as _logging

# faiss' loader logs every CPU-specific build it could not import (harmless) at INFO level
_logging.getLogger("faiss.loader").setLevel(_logging.WARNING)

from src.utils.quiet import quiet_third_party as _quiet  # noqa: E402
from src.utils.resolvers import register as _register_resolvers  # noqa: E402

_register_resolvers()
_quiet()
