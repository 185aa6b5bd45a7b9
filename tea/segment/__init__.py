"""Stage one of TEA: segmenters behind one protocol (``Segmenter``: BGR image -> list of ``Segment``).

Choose one with the ``segmenter=`` Hydra group: ``sam2`` (tea.segment.sam2.Sam2Segmenter, SAM 2.1 via transformers),
``superpixel`` (tea.segment.superpixel.SuperpixelSegmenter, OpenCV, the CPU default) or ``zone``
(tea.segment.zone.ZoneSegmenter, the "w/o segmentation" ablation). Importing this package stays light: torch,
transformers and cv2 load when a segmenter first runs.
"""

from tea.segment.base import Segmenter, SegmenterBase, segments_from_entry, segments_to_entry

__all__ = ["Segmenter", "SegmenterBase", "segments_from_entry", "segments_to_entry"]
