"""Features: scan segmentation (clustering, split-and-merge), line fits with covariances, the one
line-extraction pipeline (`extract_lines` + `ExtractionConfig`), the paper's cost model."""

from __future__ import annotations

from typing import TYPE_CHECKING

from loc2d._lazy import lazy_exports

if TYPE_CHECKING:
    from loc2d.features.config import ExtractionConfig as ExtractionConfig
    from loc2d.features.config import RefineMode as RefineMode
    from loc2d.features.extract import ExtractedLines as ExtractedLines
    from loc2d.features.extract import extract_lines as extract_lines
    from loc2d.features.linefit import REASONS as REASONS
    from loc2d.features.linefit import CovarianceMode as CovarianceMode
    from loc2d.features.linefit import FitMethod as FitMethod
    from loc2d.features.linefit import LineFit as LineFit
    from loc2d.features.linefit import fit_line as fit_line
    from loc2d.features.linefit import fit_ranges as fit_ranges
    from loc2d.features.segmentation import Segmentation as Segmentation
    from loc2d.features.segmentation import SegmentationConfig as SegmentationConfig
    from loc2d.features.segmentation import segment_scan as segment_scan

#: public name -> defining module (imported on first access)
_EXPORTS = {
    "CovarianceMode": "linefit",
    "ExtractionConfig": "config",
    "FitMethod": "linefit",
    "RefineMode": "config",
    "ExtractedLines": "extract",
    "LineFit": "linefit",
    "REASONS": "linefit",
    "Segmentation": "segmentation",
    "SegmentationConfig": "segmentation",
    "extract_lines": "extract",
    "fit_line": "linefit",
    "fit_ranges": "linefit",
    "segment_scan": "segmentation",
}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
__all__ = [
    "REASONS",
    "CovarianceMode",
    "ExtractedLines",
    "ExtractionConfig",
    "FitMethod",
    "LineFit",
    "RefineMode",
    "Segmentation",
    "SegmentationConfig",
    "extract_lines",
    "fit_line",
    "fit_ranges",
    "segment_scan",
]
