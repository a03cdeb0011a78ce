# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Finding the H marking in an image: its 8 edge lines, 16 grid points and 12 corners.

One module per stage, each callable on a window of the image (coordinates always in full-image
pixels):

1. :mod:`.regions`: bright and dark regions against a local mean; their outlines.
2. :mod:`.shape`: H-shaped outlines reduced to 12 labelled corners.
3. :mod:`.edges` and :mod:`.lines`: sub-pixel edge points across every side, read from the raw
   image at their distorted positions; the 8 marker lines fitted per set through one
   vanishing point.
4. :mod:`.checks`: polarity, contrast and the cross ratios of the configured marker.

:mod:`.detector` chains them; pose and the final reprojection check are
:class:`helipad_pose.core.estimator.Estimator`'s. Thresholds: :class:`DetectorConfig`.
"""

from .config import DetectorConfig, StreamSearch
from .detector import find_candidates, refine_candidate
from .regions import find_regions
from .results import Candidate, EdgeSamples, MarkerLines, Region, Rejection, STAGES, StageTimes
from .shape import h_outlines
from ..marker import grid_to_corners


__all__ = ['Candidate', 'DetectorConfig', 'EdgeSamples', 'MarkerLines', 'Region', 'Rejection',
           'STAGES', 'StageTimes', 'StreamSearch', 'find_candidates', 'find_regions',
           'grid_to_corners', 'h_outlines', 'refine_candidate']
