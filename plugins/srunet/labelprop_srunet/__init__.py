"""labelprop-srunet: the SRU-Net (MinkUNet) segmenter on a torch-only sparse convolution.

Registers ``segmenter=srunet`` (MinkUNet18/34, planes 32..96, voxel 0.05 m) and
``segmenter=srunet_small`` (narrow preset for CPU / demos) through the
``labelprop.plugins`` entry point.
"""

from labelprop_srunet.segmenter import SRUNetSegmenter, SRUNetSmallSegmenter

__all__ = ["SRUNetSegmenter", "SRUNetSmallSegmenter"]
