# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Photometric (model-based) refinement of the H's pose: intensities, not edge crossings.

Small and blurred H's are measured by fitting the blurred H model to the pixels around it,
from the line-based pose: :class:`PhotometricRefiner` (one per camera) and its result
:class:`PhotometricPose`. :mod:`.model` holds the H's intensities and their derivatives
(:mod:`.terms` what its pixels share and the corners, :mod:`.gauss` the normal
distribution's functions, :mod:`.surround` a ring painted around the H), :mod:`.pixels`
which pixels are read and the image's noise, :mod:`.fit` the fit's course (:mod:`.solver`
its parameters and Levenberg-Marquardt steps), :mod:`.uncertainty` its residuals, loss and
covariance, :mod:`.proportions` whether the marking is the configured one, :mod:`.rows`
rows shifted across the H (a rolling shutter), :mod:`.start` its inputs' checks,
:mod:`.results` its settings, result and error.
"""

from .fit import PhotometricRefiner
from .results import PhotometricConfig, PhotometricError, PhotometricPose, REASONS

__all__ = ['PhotometricConfig', 'PhotometricError', 'PhotometricPose', 'PhotometricRefiner',
           'REASONS']
