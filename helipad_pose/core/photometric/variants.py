# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The fit's ``auto`` settings: a refiner for each value, picked or compared per fit.

``lighting='auto'`` picks the lighting ramp by the clipped share around the start
(:data:`.fit.RAMP_CLIPPED_SHARE`). ``tone_curve='auto'`` fits in each tone curve and judges
first the fit whose residuals are the smaller: the camera's curve told by its pixels (the
other's is published where only it passes, :func:`published_fit`). A blurred edge
encoded through another curve than the model's is skewed, its bright side steeper than its
dark one, which no blur and dilation of the model mimics on both sides of a stroke. On the
conditions benchmark's renders (effects blurred in linear light, encoded in sRGB, the plain
path blurred in grey levels) the motion-blurred H's came out as with ``srgb`` (orientation
median 0.25°) and the plain path's as with ``linear`` (0.11°).
"""

from __future__ import annotations

import copy
from dataclasses import replace
from typing import Callable, Iterable, TYPE_CHECKING

import numpy as np

from .results import PhotometricError, PhotometricPose
from .solver import Solver

if TYPE_CHECKING:
    from .fit import PhotometricRefiner

#: The lightings ``lighting='auto'`` picks from.
LIGHTINGS = ('constant', 'gradient')


def variants(refiner: PhotometricRefiner, name: str, values: tuple[str, ...],
             ) -> dict[str, PhotometricRefiner]:
    """Return a refiner for each of ``values`` of setting ``name`` where it is 'auto', else {}.

    Each shares the camera's model and undistorter, with a configuration and solver of its
    own (and, for a tone curve, its own lightings).
    """
    out = {}
    if getattr(refiner.config, name) != 'auto':
        return out
    for value in values:
        fixed = copy.copy(refiner)
        fixed.config = replace(refiner.config, **{name: value})
        fixed.solver = Solver(refiner.model, refiner.marker, fixed.config, refiner._focal)
        fixed._by_tone = {}
        fixed._by_lighting = variants(fixed, 'lighting', LIGHTINGS)
        out[value] = fixed
    return out


def misfit(fit: PhotometricPose, noise: float) -> float:
    """Return the fit's mean squared residual, each capped at 3 ``noise`` sigmas, grey levels².

    Over all its pixels, so that a fit that calls more of them outliers does not look the
    better for it (an outlier costs the cap). ``noise``: one scale for every fit compared
    (each fit's own estimate, from its flat pixels, can differ many times over).
    """
    cap = 9.0 * max(noise, 0.3) ** 2
    return float(np.mean(np.minimum(fit.residuals ** 2, cap))) if len(fit.residuals) else cap


def better_fit(refiners: Iterable[PhotometricRefiner], image: np.ndarray, R: np.ndarray,
               t: np.ndarray, blur_sigma_px: float | None, twin_open: bool) -> PhotometricPose:
    """Return the fit, of one by each refiner, the less misfit (:func:`misfit`).

    Their residuals are capped at the larger of their noise estimates: a fit whose misfit
    drove its own estimate down (0.3 grey levels, a third of its pixels outliers, where the
    other's was 8.7) is not the better for it. The runner-up is kept as its ``other_curve``
    (see :func:`published_fit`). Raises the first refiner's error when none fits.
    """
    fits, errors = [], []
    for refiner in refiners:
        try:
            fits.append(refiner.refine(image, R, t, blur_sigma_px, twin_open))
        except PhotometricError as err:
            errors.append(err)
    if not fits:
        raise errors[0]
    noise = max(f.noise_sigma for f in fits)
    fits.sort(key=lambda f: misfit(f, noise))
    return replace(fits[0], other_curve=fits[1]) if len(fits) > 1 else fits[0]


def published_fit(fit: PhotometricPose, verdict: Callable[[PhotometricPose], tuple[str, bool]]
                  ) -> tuple[PhotometricPose, str, bool]:
    """Return the fit to publish, why it may not be ('' if it may) and ``verdict``'s flag.

    The better-fitting curve's fit is judged first; where it may not be published, the
    other curve's (``fit.other_curve``) is, if it passes the same verdict a told curve's
    fit passes. Both curves describe a camera, and the pixels do not always prefer the one
    whose fit is right: on a simulated camera's hover (grey levels blurred as they are) the
    sRGB fit explained the landing pad better in 10 of 12 frames, and was refused in one
    (too uncertain). Not where the better fit measured another marking's proportions or
    found its planar twin as likely: those speak of the scene, not of the fit, and a worse
    explanation of the pixels does not overrule them.
    """
    why, flag = verdict(fit)
    if why and fit.other_curve is not None and fit.proportions_match and not fit.ambiguous:
        other_why, other_flag = verdict(fit.other_curve)
        if not other_why:
            return fit.other_curve, other_why, other_flag
    return fit, why, flag
