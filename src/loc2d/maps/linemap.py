"""Line-segment maps: segments ``(M, 2, 2)`` in the world frame plus their normal-form lines."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from loc2d._files import read_json, write_text
from loc2d._typing import ArrayLike, FloatArray, IntArray
from loc2d.errors import MapFormatError
from loc2d.geometry.lines import segment_lengths, segments_to_lines

MAP_FORMAT = "loc2d.linemap/1"


@dataclass(frozen=True, eq=False)
class LineMap:
    """A map of M line segments in the world frame.

    Attributes
    ----------
    segments : ndarray, shape (M, 2, 2)
        End points of each segment.
    r, psi : ndarray, shape (M,)
        Normal-form parameters of each segment's line (world frame, r ≥ 0).
    support : ndarray, shape (M,)
        How many observations support each segment (1 for hand-made maps).
    name : str
    meta : dict
        Free-form information (source, counts, waypoints, ...).
    extraction : dict or None
        For a map built from scans: the line-extraction config it was built with, as plain data
        (`loc2d.features.ExtractionConfig.to_dict`; ``ExtractionConfig.from_dict`` reads it back);
        None for hand-made maps and maps saved before it was recorded.
    """

    segments: FloatArray
    r: FloatArray
    psi: FloatArray
    support: IntArray
    name: str = "map"
    meta: dict[str, Any] = field(default_factory=dict)
    extraction: dict[str, Any] | None = None

    @classmethod
    def from_segments(
        cls,
        segments: ArrayLike,
        *,
        name: str = "map",
        support: ArrayLike | None = None,
        meta: dict[str, Any] | None = None,
        extraction: dict[str, Any] | None = None,
    ) -> LineMap:
        """Build a map from segments ``(M, 2, 2)``; rejects zero-length or non-finite segments."""
        s = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
        if not np.all(np.isfinite(s)):
            raise MapFormatError(f"map {name!r}: segment coordinates must be finite")
        lengths = segment_lengths(s)
        if np.any(lengths <= 0):
            bad = int(np.flatnonzero(lengths <= 0)[0])
            raise MapFormatError(f"map {name!r}: segment {bad} has zero length")
        r, psi = segments_to_lines(s) if len(s) else (np.zeros(0), np.zeros(0))
        sup = (
            np.ones(len(s), dtype=np.intp)
            if support is None
            else np.asarray(support, dtype=np.intp).reshape(len(s))
        )
        for arr in (s, r, psi, sup):
            arr.setflags(write=False)
        if extraction is not None and not isinstance(extraction, dict):
            raise MapFormatError(f"map {name!r}: field 'extraction' must be an object")
        return cls(s, r, psi, sup, name, dict(meta or {}), None if extraction is None else dict(extraction))

    def __len__(self) -> int:
        return int(self.segments.shape[0])

    @property
    def lengths(self) -> FloatArray:
        """Segment lengths, shape (M,)."""
        return segment_lengths(self.segments)

    @property
    def bounds(self) -> FloatArray:
        """``[[xmin, ymin], [xmax, ymax]]`` of all end points."""
        pts = self.segments.reshape(-1, 2)
        return np.stack([pts.min(axis=0), pts.max(axis=0)])

    def to_dict(self) -> dict[str, Any]:
        """The map as JSON-ready data (format ``loc2d.linemap/1``; ``extraction`` only when known)."""
        out: dict[str, Any] = {
            "format": MAP_FORMAT,
            "name": self.name,
            "segments": self.segments.tolist(),
            "support": self.support.tolist(),
            "meta": self.meta,
        }
        if self.extraction is not None:
            out["extraction"] = self.extraction
        return out

    @classmethod
    def from_dict(cls, data: Any, *, source: str = "<dict>") -> LineMap:
        if not isinstance(data, dict):
            raise MapFormatError(f"{source}: a line map must be a JSON object")
        if data.get("format") != MAP_FORMAT:
            raise MapFormatError(
                f"{source}: field 'format' must be {MAP_FORMAT!r}, got {data.get('format')!r}"
            )
        segs = data.get("segments")
        shape_msg = f"{source}: field 'segments' must be a list of [[x0, y0], [x1, y1]] with numbers"
        try:
            arr = np.asarray(segs, dtype=np.float64)
        except (TypeError, ValueError):
            raise MapFormatError(shape_msg) from None
        if arr.ndim != 3 or arr.shape[1:] != (2, 2):
            if not (arr.size == 0):
                raise MapFormatError(shape_msg)
            arr = arr.reshape(0, 2, 2)
        support = data.get("support")
        if support is not None and len(support) != len(arr):
            raise MapFormatError(f"{source}: field 'support' must have one entry per segment")
        try:
            return cls.from_segments(
                arr,
                name=str(data.get("name", Path(source).stem)),
                support=support,
                meta=data.get("meta") or {},
                extraction=data.get("extraction"),
            )
        except MapFormatError as exc:
            raise MapFormatError(f"{source}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write the map as JSON (format ``loc2d.linemap/1``), atomically."""
        write_text(path, json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> LineMap:
        """Read a map written by `save`. Errors name the file and the field."""
        return cls.from_dict(read_json(path, "map", MapFormatError), source=str(path))
