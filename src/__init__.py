"""pdr-vpr: visual-inertial pedestrian localization (MSGC-NetVLAD, MDR-PDR, GES Kalman fusion)."""
import logging as _logging

# faiss' loader logs every CPU-specific build it could not import (harmless) at INFO level
_logging.getLogger("faiss.loader").setLevel(_logging.WARNING)

from src.utils.quiet import quiet_third_party as _quiet  # noqa: E402
from src.utils.resolvers import register as _register_resolvers  # noqa: E402

_register_resolvers()


def _city_dir(*args):  # ${city_dir:...}: the synthetic city's folder name (data layer), imported when first used
    from src.data.synthetic.naming import city_dir

    return city_dir(*args)


from omegaconf import OmegaConf as _OmegaConf  # noqa: E402

if not _OmegaConf.has_resolver("city_dir"):
    _OmegaConf.register_new_resolver("city_dir", _city_dir, use_cache=False)
_quiet()
