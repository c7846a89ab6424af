"""KPConv backbone plugin for labelprop: segmenters ``kpconv`` and ``kpconv_small``.

Loaded through the ``labelprop.plugins`` entry point ``kpconv``; the registry
collects the tagged segmenter classes this module exposes.
"""

from labelprop_kpconv.segmenter import KPConvSegmenter, KPConvSmallSegmenter

__all__ = ["KPConvSegmenter", "KPConvSmallSegmenter"]
