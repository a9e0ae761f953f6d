"""Run by sphinx-gallery before each tutorial (``reset_modules`` in ``conf.py``)."""

import logging
import warnings


def quiet_warnings(gallery_conf, fname, when=None):
    """Hides library deprecation and future warnings and TorchRL's info logs."""
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=FutureWarning)
    warnings.filterwarnings("ignore", category=UserWarning, module="torchrl")
    logging.getLogger("torchrl").setLevel(logging.WARNING)
