"""gins: INS/DR integrated navigation post-processing for underwater gliders.

The library API lives in the sub-packages (``gins.io`` for logs, ``gins.frames``
and ``gins.earth`` for conventions, ...); the ``gins`` command is a thin click
layer over it (``gins.cli``).
"""

__version__ = "0.1.0"
