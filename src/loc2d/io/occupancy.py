"""ROS ``map_server`` occupancy-grid maps (YAML + PGM/PNG) read and written.

The format (ROS ``map_server`` documentation, "Map format"): a YAML file names the image and gives its
geometry and interpretation; all of ``image``, ``resolution``, ``origin``, ``negate``,
``occupied_thresh`` and ``free_thresh`` are required, ``mode`` (``trinary`` | ``scale`` | ``raw``) is
optional and ``trinary`` by default. ``image`` is absolute or relative to the YAML file's folder.
``origin`` is the pose ``(x, y, yaw)`` of the lower-left pixel, so the image's BOTTOM row is the grid's
row 0 (`loc2d.maps.grid.OccupancyGrid` keeps the ROS message order).

A pixel's value x (colour channels averaged, alpha left out) becomes an occupancy probability
``p = (255 − x) / 255`` (``negate``: ``p = x / 255``), then

* ``trinary``: ``p > occupied_thresh`` → 100, ``p < free_thresh`` → 0, otherwise −1 (unknown);
* ``scale``: as trinary at both ends, in between ``99 · (p − free_thresh) / (occupied_thresh −
  free_thresh)`` (truncated); a pixel that is not fully opaque (alpha < 255) is unknown;
* ``raw``: the value x itself (after ``negate``, ``255 − x``); 0–100 are occupancies, 255 is −1
  (the message's int8), anything else is an error.

Writing follows ``map_saver``: a trinary PGM with 0 occupied (≥ 65 %), 254 free (≤ 19 %, i.e. below
``free_thresh`` = 0.196) and 205 unknown, and ``occupied_thresh: 0.65``, ``free_thresh: 0.196``,
``negate: 0``; reading it back gives the same cells.

YAML is read with PyYAML (``yaml.safe_load``) and images with Pillow, both in the ``grid`` extra
(``pip install 'loc2d[grid]'``), imported only when a grid is read or written. Every malformed input
raises `MapFormatError` with one line naming the file and the key.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._files import write_bytes, write_text
from loc2d._typing import FloatArray
from loc2d.errors import MapFormatError
from loc2d.io.rosbag import MissingExtraError
from loc2d.maps.grid import OccupancyGrid

__all__ = [
    "GRID_SUFFIXES",
    "MapMode",
    "MapYaml",
    "pixels_to_cells",
    "read_map_yaml",
    "read_occupancy_grid",
    "write_occupancy_grid",
]

#: File name endings read as a map_server grid wherever a map is accepted.
GRID_SUFFIXES = (".yaml", ".yml")

#: map_saver's pixel values and thresholds.
PIXEL_OCCUPIED = 0
PIXEL_FREE = 254
PIXEL_UNKNOWN = 205
SAVE_OCCUPIED_THRESH = 0.65
SAVE_FREE_THRESH = 0.196


class MapMode(StrEnum):
    """How pixel values become occupancies (the YAML's ``mode``)."""

    TRINARY = "trinary"
    SCALE = "scale"
    RAW = "raw"


@dataclass(frozen=True)
class MapYaml:
    """The content of a map_server YAML file.

    Attributes
    ----------
    path : Path
        The YAML file.
    image : Path
        The image, resolved against the YAML's folder when relative.
    resolution : float
        Cell size [m/pixel].
    origin : tuple of 3 floats
        Pose of the lower-left pixel: x [m], y [m], yaw [rad].
    negate : bool
    occupied_thresh, free_thresh : float
        Probability thresholds in [0, 1].
    mode : MapMode
    """

    path: Path
    image: Path
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: MapMode = MapMode.TRINARY


def _yaml() -> Any:
    try:
        import yaml
    except ImportError:  # pragma: no cover - depends on the installation
        raise MissingExtraError("occupancy-grid maps need PyYAML: pip install 'loc2d[grid]'") from None
    return yaml


def _pil_image() -> Any:
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - depends on the installation
        raise MissingExtraError("occupancy-grid maps need Pillow: pip install 'loc2d[grid]'") from None
    return Image


def _number(doc: dict[str, Any], key: str, where: str) -> float:
    if key not in doc:
        raise MapFormatError(f"{where}: missing key {key!r}")
    v = doc[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise MapFormatError(f"{where}: key {key!r} must be a finite number, got {v!r}")
    return float(v)


def _parse_doc(doc: Any, where: str, folder: Path) -> MapYaml:
    if not isinstance(doc, dict):
        raise MapFormatError(f"{where}: a map_server YAML must be a mapping, not {type(doc).__name__}")
    if "image" not in doc:
        raise MapFormatError(f"{where}: missing key 'image'")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise MapFormatError(f"{where}: key 'image' must be a file name, got {image!r}")
    res = _number(doc, "resolution", where)
    if not res > 0:
        raise MapFormatError(f"{where}: key 'resolution' must be > 0, got {res}")
    if "origin" not in doc:
        raise MapFormatError(f"{where}: missing key 'origin'")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapFormatError(f"{where}: key 'origin' must be [x, y, yaw], got {origin!r}")
    o = tuple(_number({"origin": v}, "origin", where) for v in origin)
    if "negate" not in doc:
        raise MapFormatError(f"{where}: missing key 'negate'")
    neg = doc["negate"]
    if isinstance(neg, bool):
        negate = neg
    elif isinstance(neg, int) and neg in (0, 1):
        negate = bool(neg)
    else:
        raise MapFormatError(f"{where}: key 'negate' must be 0 or 1, got {neg!r}")
    occ = _number(doc, "occupied_thresh", where)
    free = _number(doc, "free_thresh", where)
    for key, v in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= v <= 1.0:
            raise MapFormatError(f"{where}: key {key!r} must be in [0, 1], got {v}")
    if free > occ:
        raise MapFormatError(f"{where}: key 'free_thresh' ({free}) must not exceed 'occupied_thresh' ({occ})")
    mode_value = doc.get("mode", "trinary")
    try:
        mode = MapMode(mode_value)
    except ValueError:
        raise MapFormatError(
            f"{where}: key 'mode' must be 'trinary', 'scale' or 'raw', got {mode_value!r}"
        ) from None
    img = Path(image)
    if not img.is_absolute():
        img = folder / img
    return MapYaml(Path(where), img, res, (o[0], o[1], o[2]), negate, occ, free, mode)


def read_map_yaml(path: str | Path) -> MapYaml:
    """Read and check a map_server YAML file (not its image); `MapFormatError` naming file and key."""
    p = Path(path)
    if p.is_dir():
        raise MapFormatError(f"{p}: is a folder, not a map YAML file")
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(f"{p}: no such file") from None
    except OSError as exc:
        raise MapFormatError(f"{p}: cannot read map: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise MapFormatError(f"{p}: not a text (YAML) file") from None
    yaml = _yaml()
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise MapFormatError(f"{p}{line}: not valid YAML: {problem}") from None
    return _parse_doc(doc, str(p), p.parent)


def _read_pixels(meta: MapYaml) -> tuple[FloatArray, FloatArray | None]:
    """Grey values (H, W) in 0..255 (channels averaged, top row first) and alpha (H, W) or None."""
    image_mod = _pil_image()
    where = f"{meta.path}: key 'image' ({meta.image})"
    try:
        with image_mod.open(meta.image) as im:
            im.load()
            mode = im.mode
            if mode == "P":
                im = im.convert("RGBA")
                mode = "RGBA"
            elif mode == "1":
                im = im.convert("L")
                mode = "L"
            if mode not in ("L", "LA", "RGB", "RGBA"):
                raise MapFormatError(f"{where}: image mode {mode!r} is not an 8-bit grey or colour image")
            arr = np.asarray(im, dtype=np.float64)
    except FileNotFoundError:
        raise MapFormatError(f"{where}: no such image file") from None
    except MapFormatError:
        raise
    except (OSError, ValueError, SyntaxError) as exc:  # Pillow: UnidentifiedImageError is an OSError
        raise MapFormatError(f"{where}: cannot read the image: {exc}") from None
    if arr.ndim == 2:
        return arr, None
    if arr.shape[-1] in (2, 4):
        return arr[..., :-1].mean(axis=-1), arr[..., -1]
    return arr.mean(axis=-1), None


def pixels_to_cells(grey: FloatArray, alpha: FloatArray | None, meta: MapYaml) -> np.ndarray:
    """Cells (H, W) int16 in ROS order (row 0 = the image's bottom row) from grey values (H, W) in
    0..255 with the image's top row first, by the map_server rules of ``meta`` (module notes)."""
    x = np.asarray(grey, dtype=np.float64)
    if meta.negate:
        x = 255.0 - x
    if meta.mode is MapMode.RAW:
        v = np.rint(x).astype(np.int16)
        bad = ~(((v >= 0) & (v <= 100)) | (v == 255))
        if np.any(bad):
            i, j = (int(k) for k in np.argwhere(bad)[0])
            raise MapFormatError(
                f"{meta.path}: key 'mode' is raw but pixel (row {i}, column {j}) of {meta.image} has "
                f"value {int(v[i, j])}, not an occupancy 0..100 or 255 (unknown)"
            )
        cells = np.where(v == 255, -1, v).astype(np.int16)
        return cells[::-1].copy()
    p = (255.0 - x) / 255.0
    cells = np.full(p.shape, -1, dtype=np.int16)
    if meta.mode is MapMode.SCALE:
        span = meta.occupied_thresh - meta.free_thresh
        ratio = (p - meta.free_thresh) / span if span > 0 else np.zeros_like(p)
        cells = np.trunc(99.0 * np.clip(ratio, 0.0, 1.0)).astype(np.int16)
    cells[p > meta.occupied_thresh] = 100
    cells[p < meta.free_thresh] = 0
    if meta.mode is MapMode.SCALE and alpha is not None:
        cells[alpha < 255] = -1
    return cells[::-1].copy()


def read_occupancy_grid(path: str | Path) -> OccupancyGrid:
    """Read a map_server map (YAML + image) as an `OccupancyGrid` (ROS cell order, −1/0..100)."""
    meta = read_map_yaml(path)
    grey, alpha = _read_pixels(meta)
    cells = pixels_to_cells(grey, alpha, meta)
    try:
        return OccupancyGrid.create(cells, meta.resolution, meta.origin)
    except MapFormatError as exc:
        raise MapFormatError(f"{meta.path}: {exc}") from None


def grid_to_pixels(grid: OccupancyGrid) -> np.ndarray:
    """map_saver's trinary image (H, W) uint8, top row first: 0 occupied, 254 free, 205 unknown."""
    c = grid.cells[::-1]
    px = np.full(c.shape, PIXEL_UNKNOWN, dtype=np.uint8)
    px[(c >= 0) & (c < round(100 * SAVE_FREE_THRESH))] = PIXEL_FREE
    px[c >= round(100 * SAVE_OCCUPIED_THRESH)] = PIXEL_OCCUPIED
    return px


def write_occupancy_grid(
    grid: OccupancyGrid, path: str | Path, *, image: str | None = None
) -> tuple[Path, Path]:
    """Write ``grid`` as a map_server map: the YAML at ``path`` and a trinary image beside it.

    ``image``: the image's file name (relative to the YAML's folder; default the YAML's stem +
    ``.pgm``; a ``.png`` name writes PNG). Both files are written atomically. Returns both paths.
    """
    p = Path(path)
    name = image or (p.stem + ".pgm")
    if Path(name).is_absolute() or Path(name).name != name:
        raise MapFormatError(f"image name {name!r} must be a plain file name beside the YAML")
    img_path = p.parent / name
    fmt = {".pgm": "PPM", ".png": "PNG"}.get(Path(name).suffix.lower())
    if fmt is None:
        raise MapFormatError(f"image name {name!r} must end in .pgm or .png")
    yaml = _yaml()
    buf = io.BytesIO()
    _pil_image().fromarray(grid_to_pixels(grid), mode="L").save(buf, format=fmt)
    doc = {
        "image": name,
        "resolution": float(grid.resolution),
        "origin": [float(v) for v in grid.origin],
        "negate": 0,
        "occupied_thresh": SAVE_OCCUPIED_THRESH,
        "free_thresh": SAVE_FREE_THRESH,
        "mode": "trinary",
    }
    write_bytes(img_path, buf.getvalue())
    write_text(p, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
    return p, img_path
