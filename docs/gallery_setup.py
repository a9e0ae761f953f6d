"""Run by sphinx-gallery before each tutorial (``reset_modules`` in ``conf.py``)."""

import logging
import warnings


def quiet_warnings(gallery_conf, fname, when=None):
    """Hides library deprecation, future and prototype warnings and TorchRL's info logs."""
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    warnings.filterwarnings("ignore", category=FutureWarning)
    warnings.filterwarnings("ignore", category=UserWarning, module="torchrl")
    warnings.filterwarnings(
        "ignore", message=".*experimental/prototype feature", category=UserWarning
    )
    logging.getLogger("torchrl").setLevel(logging.WARNING)
