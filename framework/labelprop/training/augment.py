"""Training augmentations (the paper's: rotation about z, scaling, local Gaussian noise) and reflectivity modes.

Each augmentation is switchable and applied with probability ``probability``
(0.5, as in the 2023 code), with a generator seeded by ``(seed, draw)``: the
same draw is augmented the same way in every run, resumed or not.

Reflectivity modes (``data.reflectivity``) map onto the segmenter's single
input channel (``segmenter.features``):

* ``without`` (default, the paper's choice): ``features=occupancy`` (a constant 1).
* ``with``: ``features=intensity`` (the reflectivity).
* ``dropout``: ``features=intensity``; 50 % of the training samples (chosen per
  draw) get their reflectivity replaced by occupancy (1.0). Validation, on the
  training sensor, uses reflectivity. At inference, reflectivity is used only
  when the sensor matches the training sensor (``segmenter.features=intensity``);
  on another sensor use ``segmenter.features=occupancy``, which a dropout
  checkpoint accepts (the channel count is the same and the network saw that input).
* ``null``: keep ``segmenter.features`` as configured (e.g. ``occupancy+intensity``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from labelprop.errors import ConfigError
from labelprop.training.samples import Sample

REFLECTIVITY_MODES = ("without", "with", "dropout")
REFLECTIVITY_FEATURES = {"without": "occupancy", "with": "intensity", "dropout": "intensity"}


def features_for(reflectivity: Optional[str], configured: str) -> str:
    """The segmenter ``features`` a reflectivity mode trains with (None keeps ``configured``)."""
    if reflectivity is None:
        return configured
    if reflectivity not in REFLECTIVITY_MODES:
        raise ConfigError(f"data.reflectivity={reflectivity!r}: choose one of {', '.join(REFLECTIVITY_MODES)} or null")
    return REFLECTIVITY_FEATURES[reflectivity]


@dataclass
class Augmentation:
    """Switches and ranges of the training augmentations.

    Attributes:
        rotation: rotate about the vertical axis through the set's centroid by
            ``U[-max_rotation, max_rotation]`` radians.
        max_rotation: the rotation's bound in radians.
        scale: isotropic scaling about the centroid by ``U[scale_min, scale_max]``.
        scale_min: the smallest scale factor.
        scale_max: the largest scale factor.
        noise: per-point Gaussian jitter of std ``noise_sigma`` metres.
        noise_sigma: the jitter's standard deviation in metres.
        probability: chance each enabled augmentation is applied to a sample.
        dropout_probability: with ``reflectivity=dropout``, chance a sample's reflectivity becomes occupancy.
    """

    rotation: bool = True
    max_rotation: float = math.pi
    scale: bool = True
    scale_min: float = 0.8
    scale_max: float = 1.2
    noise: bool = True
    noise_sigma: float = 0.001
    probability: float = 0.5
    dropout_probability: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0 or not 0.0 <= self.dropout_probability <= 1.0:
            raise ConfigError("data.augment.probability and dropout_probability must be in [0, 1]")
        if self.scale_min <= 0 or self.scale_max < self.scale_min:
            raise ConfigError(f"data.augment scale range [{self.scale_min}, {self.scale_max}] is invalid")

    def apply(self, sample: Sample, seed: int, draw: int, reflectivity: Optional[str]) -> Sample:
        """A new, augmented sample; ``sample`` is not modified."""
        rng = np.random.default_rng([int(seed), 104729, int(draw)])
        flips = rng.random(4)
        pts = sample.points.astype(np.float64)
        centre = pts.mean(axis=0) if len(pts) else np.zeros(3)
        pts = pts - centre
        if self.rotation and flips[0] < self.probability:
            a = rng.uniform(-self.max_rotation, self.max_rotation)
            c, s = math.cos(a), math.sin(a)
            pts = pts @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
        if self.scale and flips[1] < self.probability:
            pts = pts * rng.uniform(self.scale_min, self.scale_max)
        if self.noise and flips[2] < self.probability:
            pts = pts + rng.normal(0.0, self.noise_sigma, pts.shape)
        intensity = sample.intensity
        if reflectivity == "dropout" and flips[3] < self.dropout_probability:
            intensity = np.ones_like(intensity)
        return Sample(points=(pts + centre).astype(np.float32), intensity=intensity, labels=sample.labels,
                      is_current=sample.is_current, index=sample.index)


@dataclass
class Crop:
    """Spherical training crops of large samples (KPConv's input spheres).

    Whole scans and pseudo-dense clouds (100k-2M points) are far larger than a
    densified cluster; training a point backbone on them costs 10-100x a cluster
    step. With ``radius`` set, each training draw keeps the points within
    ``radius`` metres of a centre point, at most ``max_points`` of them (the
    nearest), as KPConv trains on SemanticKITTI (``in_radius``). The centre is a
    random point of the draw's class under balanced sampling (so rare classes are
    seen), else a random labelled point. Validation and inference see whole samples.

    Attributes:
        radius: sphere radius in metres; None disables cropping.
        max_points: cap on the points of a crop (the nearest to the centre are kept).
    """

    radius: Optional[float] = None
    max_points: int = 20000

    def __post_init__(self) -> None:
        if self.radius is not None and not self.radius > 0:
            raise ConfigError(f"data.crop.radius={self.radius}: must be > 0 metres, or null for no cropping")
        if self.max_points < 1:
            raise ConfigError(f"data.crop.max_points={self.max_points}: must be >= 1")

    @property
    def enabled(self) -> bool:
        return self.radius is not None

    def apply(self, sample: Sample, seed: int, draw: int, target_class: Optional[int] = None) -> Sample:
        """The crop of ``sample`` for this draw (``sample`` itself when disabled or empty)."""
        n = len(sample.points)
        if not self.enabled or n == 0:
            return sample
        rng = np.random.default_rng([int(seed), 15485863, int(draw)])
        labels = np.asarray(sample.labels)
        pool = np.flatnonzero(labels == target_class) if target_class is not None else np.zeros(0, np.int64)
        if not len(pool):
            pool = np.flatnonzero(labels >= 0)
        centre = sample.points[pool[rng.integers(len(pool))] if len(pool) else rng.integers(n)]
        d2 = np.square(sample.points - centre).sum(axis=1)
        keep = np.flatnonzero(d2 <= np.float32(self.radius) ** 2)
        if len(keep) > self.max_points:
            keep = keep[np.argpartition(d2[keep], self.max_points - 1)[: self.max_points]]
            keep.sort()
        return Sample(points=sample.points[keep], intensity=sample.intensity[keep], labels=labels[keep],
                      is_current=sample.is_current[keep], index=sample.index)
