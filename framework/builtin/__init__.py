"""Built-in stages, registered through the ``labelprop.plugins`` entry point ``builtin``.

The registry scans this module's namespace for tagged classes, exactly as it
does for a third-party plugin module.
"""

from labelprop.builtin.fusion import NetworkOverrideFuser
from labelprop.builtin.ground_truth import GroundTruthSegmenter
from labelprop.builtin.poses import DatasetPoses
from labelprop.datasets.semantickitti import SemanticKittiDataset

__all__ = ["DatasetPoses", "GroundTruthSegmenter", "NetworkOverrideFuser", "SemanticKittiDataset"]
