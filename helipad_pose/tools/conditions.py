# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The real-light conditions of the detector benchmark: frames and effects, drawn from seeds.

A *frame* is a view (lens, pose, pad, imaging) of the H at 640x480, 3-30 m, 0-45° tilt, the
whole H in view. Frame ``k`` is the same in every condition; a condition only adds its
effect, drawn from a stream of its own, with its strength spread over the ranges below (the
issue's). Negatives are the same kind of frames without the H: a blank pad, or an X or a T
where the H would be.

    from helipad_pose.tools.conditions import condition_frame
    r = condition_frame('glint', 7)              # Rendered, its truth, r.measured
    r = condition_frame('glint', 7, negative=True)
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import cv2
import numpy as np

from .effects import (BuildingShadow, Effects, Legs, MotionBlur, RollingShutter, Sensor,
                      VehicleShadow, WeatheredPatches, WetGlint, WornPaint)
from .ground_effects import vehicle_shadow_coverage
from .render import Imaging, random_view, render, Rendered, Scene
from ..core.camera import Camera
from ..core.marker import HMarker


#: name -> what the condition is (the ranges its frames spread over).
CONDITIONS = {
    'none': 'no effect (the reference)',
    'overexposed': 'exposure x2-4 in linear light: the white H and weathered pad patches clip '
                   'at 255; charge spill (bloom) 5-20 %',
    'glint': 'wet pad (diffuse x0.45-0.7, paint x0.85-0.95) and a sun glint on the H: a '
             'specular lobe peaking at 3-8x full scale, its saturated core 15-45 % of the H '
             'height across',
    'legs': 'one or two landing-gear legs from the image corners nearest the H, dark or '
            'metallic, 40-80 px wide, defocused (disk radius 3-8 px), covering 1-10 % of the H',
    'building_shadow': 'a straight shadow edge across the H: penumbra 5-20 cm on the ground, '
                       'grey levels 30-70 % darker',
    'vehicle_shadow': "the multicopter's own shadow on the H (5-15 % of it), penumbra from "
                      'its height and the sun, grey levels 30-70 % darker',
    'low_light': 'exposure x0.12-0.25, shot noise (full scale 1500-4000 e-) and read noise '
                 '(2-6 e-), sRGB tone curve',
    'worn': 'worn paint: mottled +-10-25 %, bare spots 5-25 % of the H, the outline mostly '
            'intact (chips 0-10 % of its band)',
    'motion_blur': 'linear motion blur 4-12 px in any direction (box PSF, linear light)',
    'rolling_shutter': 'rolling-shutter wobble: rows shifted 1-3 px (and up to 1 px '
                       'vertically), a sine over 0.3-1.5 frame heights',
}

SIZE = (640, 480)
RANGE_M = (3.0, 30.0)
TILT_DEG = (0.0, 45.0)


def lenses() -> list[Camera]:
    """Return the benchmark's four 640x480 lenses: two pinholes, barrel and fisheye."""
    w, h = SIZE

    def focal(hfov: float) -> float:
        return (w / 2) / math.tan(math.radians(hfov) / 2)
    return [
        Camera.from_fov(w, h, 60.0),
        Camera.from_intrinsics(focal(70.0), focal(70.0) * 1.003, w / 2 + 4.0, h / 2 - 3.0, w,
                               h, D=[-0.26, 0.07, 4e-4, -3e-4, 0.0]),
        Camera.from_fov(w, h, 85.0),
        Camera.from_intrinsics(400.0, 400.0, w / 2 - 2.0, h / 2 + 2.0, w, h,
                               D=[-0.02, 0.004, -0.001, 0.0], distortion_model='equidistant'),
    ]


@dataclass(frozen=True)
class Frame:
    """One benchmark view: what to render, without its effect."""

    camera: Camera
    rotation: np.ndarray
    translation: np.ndarray
    scene: Scene
    imaging: Imaging
    seed: int


def in_view(camera: Camera, marker: HMarker, R: np.ndarray, t: np.ndarray,
            margin: float = 3.0) -> bool:
    """Tell whether the whole H is in the image, ``margin`` pixels inside its border."""
    Xc = marker.grid_points @ R.T + t
    if np.any(Xc[:, 2] <= 0.2):
        return False
    px = camera.project(Xc)
    return bool(px.min() >= margin and px[:, 0].max() <= camera.width - 1 - margin
                and px[:, 1].max() <= camera.height - 1 - margin)


def frame(k: int, negative: bool = False, seed0: int = 17_000) -> Frame:
    """Return benchmark frame ``k``.

    Negatives are frames of their own without the H: a blank pad, an X or a T in turn.
    """
    seed = seed0 + k + (500_000 if negative else 0)
    rng = np.random.default_rng(seed)
    camera = lenses()[k % 4]
    marker = HMarker()
    scene = Scene(marker=marker, polarity='light' if rng.random() < 0.75 else 'dark',
                  circle=bool(rng.random() < 0.8), perimeter=bool(rng.random() < 0.7),
                  letters=bool(rng.random() < 0.2),
                  texture=str(rng.choice(['grass', 'asphalt', 'smooth', 'flat'])),
                  show_h=not negative, decoy=(None, 'X', 'T')[k % 3] if negative else None)
    imaging = Imaging(blur_sigma=float(rng.uniform(0.5, 1.0)),
                      noise_sigma=float(rng.uniform(1.5, 3.0)))
    for _ in range(1000):
        R, t = random_view(rng, camera, RANGE_M, TILT_DEG, margin=0.05)
        if in_view(camera, marker, R, t):
            break
    else:
        raise RuntimeError(f'no view of the whole H found for frame {k}')
    return Frame(camera, R, t, scene, imaging, seed)


def _on_h(rng: np.random.Generator, marker: HMarker) -> tuple[float, float]:
    """Return a random point on the H's paint, metres."""
    poly = marker.polygon().astype(np.float32)
    while True:
        p = (rng.uniform(-marker.width / 2, marker.width / 2),
             rng.uniform(-marker.height / 2, marker.height / 2))
        if cv2.pointPolygonTest(poly, (float(p[0]), float(p[1])), False) > 0:
            return p


def _shadow_darkening(rng: np.random.Generator) -> float:
    """Return a linear-light darkening that makes grey levels 30-70 % darker (sRGB ~ 2.2)."""
    return 1.0 - (1.0 - rng.uniform(0.3, 0.7)) ** 2.2


def _vehicle_shadow(rng: np.random.Generator, marker: HMarker) -> VehicleShadow:
    """Return a vehicle shadow on the H whose span covers a 5-15 % share of it."""
    target = rng.uniform(0.05, 0.15)
    centre, heading = _on_h(rng, marker), rng.uniform(0, 2 * np.pi)
    arms, dark = int(rng.choice([4, 6, 8])), _shadow_darkening(rng)
    lo, hi = 0.05 * marker.size, 1.5 * marker.size
    for _ in range(14):
        span = 0.5 * (lo + hi)
        cover = vehicle_shadow_coverage(marker, VehicleShadow(centre, heading, span, arms))
        lo, hi = (span, hi) if cover < target else (lo, span)
    return VehicleShadow(centre, heading, 0.5 * (lo + hi), arms, dark)


def sample_effects(condition: str, rng: np.random.Generator, f: Frame) -> Effects | None:
    """Return the effects of ``condition`` for frame ``f`` (None for ``none``)."""
    m = f.scene.marker
    scale = m.size / 3.0      # the ranges are for the 3 m ICAO H
    w, h = f.camera.width, f.camera.height
    if condition == 'none':
        return None
    if condition == 'overexposed':
        exposure = rng.uniform(2.0, 4.0)
        # Patches bright enough to clip at this exposure (linear 1.1-1.8 x full scale).
        lin = min(rng.uniform(1.1, 1.8) / exposure, 0.8)
        level = 255.0 * (1.055 * lin ** (1 / 2.4) - 0.055)
        return Effects(weathered=WeatheredPatches(rng.uniform(0.1, 0.25), level,
                                                  rng.uniform(0.3, 0.6) * scale),
                       sensor=Sensor(exposure, rng.uniform(0.05, 0.2), rng.uniform(2.0, 6.0)))
    if condition == 'glint':
        peak = rng.uniform(3.0, 8.0)
        point = _on_h(rng, m)
        rng_m = float(np.linalg.norm(f.translation))
        # The lobe is saturated (above ~0.6 over the wet paint) within sqrt(2 ln(peak/0.6))
        # sigma of its centre; seen from rng_m, that angle spans the core on the ground.
        core = rng.uniform(0.15, 0.45) * m.height / 2
        lobe = math.degrees(core / rng_m / math.sqrt(2 * math.log(peak / 0.6)))
        return Effects(wet=WetGlint(point, lobe, peak, rng.uniform(0.45, 0.7),
                                    rng.uniform(0.85, 0.95)))
    if condition == 'legs':
        centre = f.camera.project(f.translation[None])[0]
        corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]])
        order = np.argsort(np.linalg.norm(corners - centre, axis=1))
        n = 1 + int(rng.random() < 0.5)
        metallic = rng.random() < 0.5
        return Effects(legs=Legs(
            tuple(int(c) for c in order[:n]), tuple(rng.uniform(-0.15, 0.15, n)),
            rng.uniform(40, 80) * w / 640, rng.uniform(0.01, 0.10),
            rng.uniform(3.0, 8.0) * w / 640, 'metallic' if metallic else 'dark',
            rng.uniform(0.1, 0.3) if metallic else rng.uniform(0.01, 0.04)))
    if condition == 'building_shadow':
        return Effects(building_shadow=BuildingShadow(
            rng.uniform(0, 2 * np.pi), rng.uniform(-0.35, 0.35) * m.height,
            rng.uniform(0.05, 0.2) * scale, _shadow_darkening(rng)))
    if condition == 'vehicle_shadow':
        return Effects(vehicle_shadow=_vehicle_shadow(rng, m))
    if condition == 'low_light':
        return Effects(sensor=Sensor(rng.uniform(0.12, 0.25), full_well_e=rng.uniform(1500, 4000),
                                     read_noise_e=rng.uniform(2.0, 6.0)))
    if condition == 'worn':
        return Effects(worn=WornPaint(rng.uniform(0.1, 0.25), rng.uniform(0.1, 0.4) * scale,
                                      rng.uniform(0.05, 0.25), rng.uniform(0.1, 0.3) * scale,
                                      rng.uniform(0.03, 0.08) * scale, rng.uniform(0.0, 0.1)))
    if condition == 'motion_blur':
        return Effects(motion=MotionBlur(rng.uniform(4.0, 12.0), rng.uniform(0, np.pi)))
    if condition == 'rolling_shutter':
        return Effects(rolling_shutter=RollingShutter(
            rng.uniform(1.0, 3.0), rng.uniform(0.3, 1.5) * h, rng.uniform(0, 2 * np.pi),
            rng.uniform(0.0, 1.0), rng.uniform(0, 2 * np.pi)))
    raise ValueError(f'unknown condition {condition!r}; one of {", ".join(CONDITIONS)}')


def condition_frame(condition: str, k: int, negative: bool = False,
                    seed0: int = 17_000) -> Rendered:
    """Render frame ``k`` (:func:`frame`) under ``condition``; ``measured`` says how strong."""
    if condition not in CONDITIONS:
        raise ValueError(f'unknown condition {condition!r}; one of {", ".join(CONDITIONS)}')
    f = frame(k, negative, seed0)
    rng = np.random.default_rng([f.seed, list(CONDITIONS).index(condition)])
    effects = sample_effects(condition, rng, f)
    return render(f.camera, f.rotation, f.translation, f.scene, f.imaging, f.seed, effects)
