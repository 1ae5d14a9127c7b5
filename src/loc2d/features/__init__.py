"""Features: scan segmentation (clustering, split-and-merge), line fits with covariances, the cost model."""

from loc2d.features.extract import ExtractedLines, extract_lines
from loc2d.features.linefit import REASONS, LineFit, fit_line, fit_ranges
from loc2d.features.segmentation import Segmentation, SegmentationConfig, segment_scan

__all__ = [
    "REASONS",
    "ExtractedLines",
    "LineFit",
    "Segmentation",
    "SegmentationConfig",
    "extract_lines",
    "fit_line",
    "fit_ranges",
    "segment_scan",
]
