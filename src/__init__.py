"""pdr-vpr: visual-inertial pedestrian localization (MSGC-NetVLAD, MDR-PDR, GES Kalman fusion)."""
import logging as _logging

# faiss' loader logs every CPU-specific build it could not import (harmless) at INFO level
_logging.getLogger("faiss.loader").setLevel(_logging.WARNING)
