"""meshcat-python, imported once without its import-time deprecation noise.

meshcat 0.3.2 imports pyzmq's deprecated ``zmq.eventloop.ioloop`` when it loads; the warning is
about meshcat's code, not ours, and there is nothing for a user to act on.
"""

from __future__ import annotations

import warnings

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", r"zmq\.eventloop\.ioloop is deprecated", DeprecationWarning)
    import meshcat
    import meshcat.geometry as mg
    import meshcat.transformations as mtf
    from meshcat.animation import Animation

__all__ = ["Animation", "meshcat", "mg", "mtf"]
