"""loc2d: 2D mobile-robot localization against a known map.

Layers (each imports only the ones below it)::

    cli > experiments > io, plot > sim > estimation > features > sensors > maps > geometry, sets

See ``DESIGN.md`` conventions: SI units, radians inside, poses ``[..., 3]`` = ``[x, y, heading]``.
"""

from loc2d.errors import Loc2dError

__all__ = ["Loc2dError", "__version__"]
__version__ = "0.1.0"
