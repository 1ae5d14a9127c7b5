"""Line-map files (JSON, format ``loc2d.linemap/1``) read and written with messages naming the file and
the JSON field: `load_line_map` checks every segment's shape before `loc2d.maps.linemap.LineMap`
builds the map; `save_line_map` writes atomically. A ROS map_server occupancy grid (``.yaml``/``.yml``)
is accepted wherever a line map is: `load_line_map` extracts its wall lines on load
(`loc2d.features.grid_lines.extract_grid_lines`)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from loc2d._files import write_text
from loc2d.errors import MapFormatError
from loc2d.maps.linemap import LineMap

__all__ = ["load_line_map", "save_line_map"]


def _check_segments(segments: Any, source: str) -> None:
    if not isinstance(segments, list):
        raise MapFormatError(f"{source}: field 'segments' must be a list of [[x0, y0], [x1, y1]]")
    for i, seg in enumerate(segments):
        if not isinstance(seg, list) or len(seg) != 2:
            raise MapFormatError(f"{source}: field 'segments[{i}]' must be two points [[x0, y0], [x1, y1]]")
        for j, point in enumerate(seg):
            where = f"segments[{i}][{j}]"
            if not isinstance(point, list) or len(point) != 2:
                n = len(point) if isinstance(point, list) else "no"
                raise MapFormatError(f"{source}: field '{where}' must be a point [x, y], got {n} coordinates")
            for v in point:
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise MapFormatError(
                        f"{source}: field '{where}' has a coordinate that is not a finite number: {v!r}"
                    )


def load_line_map(path: str | Path) -> LineMap:
    """Read a line map; `MapFormatError` naming the file and the field for anything malformed.

    A ``.yaml``/``.yml`` file is read as a map_server occupancy grid and its wall lines extracted
    (needs the ``grid`` extra)."""
    p = Path(path)
    if p.suffix.lower() in (".yaml", ".yml"):
        return _grid_line_map(p)
    if p.is_dir():
        raise MapFormatError(f"{p}: is a folder, not a map file")
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(f"{p}: no such file") from None
    except OSError as exc:
        raise MapFormatError(f"{p}: cannot read map: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise MapFormatError(f"{p}: not a text (JSON) map file") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MapFormatError(f"{p}:{exc.lineno}: not valid JSON: {exc.msg}") from None
    if isinstance(data, dict) and "segments" in data:
        _check_segments(data["segments"], str(p))
    return LineMap.from_dict(data, source=str(p))


def _grid_line_map(p: Path) -> LineMap:
    from loc2d.features.grid_lines import extract_grid_lines
    from loc2d.io.occupancy import read_occupancy_grid

    grid = read_occupancy_grid(p)
    return extract_grid_lines(grid, name=p.stem, meta={"source": str(p)}).line_map


def save_line_map(line_map: LineMap, path: str | Path) -> Path:
    """Write ``line_map`` as JSON atomically; returns the path."""
    return write_text(path, json.dumps(line_map.to_dict(), indent=1))
