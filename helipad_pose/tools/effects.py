# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the renderer's real-light effects are: their physical parameters, checked.

Each effect is a frozen dataclass of physical quantities; :class:`Effects` combines any of
them and is passed to :func:`helipad_pose.tools.render.render`. The implementations are in
:mod:`.ground_effects` (on the pad: paint, water, shadows) and :mod:`.camera_effects` (in the
camera: legs in front of the lens, motion, the sensor). None of them moves the H: the ground
truth of a render is the same with or without effects. Everything random in them (noise
fields, sensor noise) is drawn from the render's seed.

Radiance is *linear light*, relative to the scene's colours decoded from sRGB (a white H,
240 grey, is 0.87; the sensor's full scale is 1.0). Ground quantities are metres in the marker
frame (z = 0 plane); image quantities are pixels of the raw (distorted) image.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math


def _check(name: str, value: float, lo: float, hi: float) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f'{name} must be in [{lo}, {hi}], got {value}')


@dataclass(frozen=True)
class WeatheredPatches:
    """Brighter weathered patches on the pad (worn-off coating, dry concrete), under the paint.

    Attributes:
        fraction: share of the pad's area they cover, 0-1.
        level: their grey level (sRGB, 0-255), e.g. 180-215: with a long exposure they clip.
        scale: typical patch size, metres.
    """

    fraction: float = 0.25
    level: float = 200.0
    scale: float = 0.5

    def __post_init__(self) -> None:
        _check('fraction', self.fraction, 0.0, 1.0)
        _check('level', self.level, 0.0, 255.0)
        _check('scale', self.scale, 1e-3, 1e3)


@dataclass(frozen=True)
class WornPaint:
    """Worn H paint: mottled reflectance and bare spots where the pad shows through.

    Attributes:
        mottle: standard deviation of the paint's relative reflectance (0.2 = ±20 %).
        mottle_scale: size of the mottling, metres.
        bare: share of the paint's area worn down to the pad, 0-1 (away from the outline).
        spot_scale: size of the bare spots, metres.
        edge_margin: bare spots stay this far inside the outline, metres ...
        edge_chips: ... except chips that take this share of the band along the outline.
    """

    mottle: float = 0.2
    mottle_scale: float = 0.1
    bare: float = 0.15
    spot_scale: float = 0.1
    edge_margin: float = 0.05
    edge_chips: float = 0.05

    def __post_init__(self) -> None:
        _check('mottle', self.mottle, 0.0, 1.0)
        _check('bare', self.bare, 0.0, 0.9)
        _check('edge_chips', self.edge_chips, 0.0, 1.0)
        for name in ('mottle_scale', 'spot_scale'):
            _check(name, getattr(self, name), 1e-3, 1e3)
        _check('edge_margin', self.edge_margin, 0.0, 1e3)


@dataclass(frozen=True)
class WetGlint:
    """A wet pad: darker porous ground, and the sun's specular reflection off the water film.

    The sun is placed where its mirror image is seen at ``point``: the glint's centre is there
    whatever the camera pose. Its lobe is Gaussian in the angle between the mirrored view ray
    and the sun, so it covers more ground from further away.

    Attributes:
        point: (x, y) of the glint centre on the ground, marker frame, metres.
        lobe_deg: standard deviation of the specular lobe, degrees (surface roughness).
        peak: radiance at the lobe centre (linear, 1 = the sensor's full scale): above 1 the
            core saturates.
        darkening: factor on the wet ground's and pad's diffuse radiance (0.5: half as bright).
        paint_darkening: the same for the paint (non-porous, darkens less).
    """

    point: tuple[float, float] = (0.0, 0.0)
    lobe_deg: float = 2.0
    peak: float = 4.0
    darkening: float = 0.55
    paint_darkening: float = 0.9

    def __post_init__(self) -> None:
        _check('lobe_deg', self.lobe_deg, 0.01, 45.0)
        _check('peak', self.peak, 0.0, 1e3)
        _check('darkening', self.darkening, 0.0, 1.0)
        _check('paint_darkening', self.paint_darkening, 0.0, 1.0)
        for v in self.point:
            _check('point', v, -1e6, 1e6)


@dataclass(frozen=True)
class BuildingShadow:
    """A straight shadow edge across the pad (a building's roof line in the sun).

    The penumbra is that of the sun's disk cut by a straight edge: full ``penumbra`` width on
    the ground (the edge's height × the sun's 0.0093 rad diameter), its profile the disk's
    visible area.

    Attributes:
        angle: direction of the edge on the ground, radians from marker +x.
        offset: signed distance of the edge from the H centre, metres; the shadow is on the
            side of +normal, normal = (-sin, cos)(angle).
        penumbra: full width of the penumbra on the ground, metres.
        darkening: fraction of the radiance the shadow takes away (linear light; 0.6: the
            shade is 40 % of the sunlit).
    """

    angle: float = 0.0
    offset: float = 0.0
    penumbra: float = 0.1
    darkening: float = 0.5

    def __post_init__(self) -> None:
        _check('angle', self.angle, -1e3, 1e3)
        _check('offset', self.offset, -1e6, 1e6)
        _check('penumbra', self.penumbra, 0.0, 1e3)
        _check('darkening', self.darkening, 0.0, 1.0)


@dataclass(frozen=True)
class VehicleShadow:
    """The vehicle's own shadow on the pad: a multicopter's silhouette seen from above.

    A flat silhouette parallel to the ground casts an undistorted copy of itself in the sun;
    its penumbra is the vehicle's height above the pad times the sun's angular diameter
    (0.0093 rad) unless ``penumbra`` is given.

    Attributes:
        centre: (x, y) of the shadow's centre, marker frame, metres.
        heading: the silhouette's rotation, radians.
        span: motor-to-motor diagonal plus a rotor, metres.
        arms: 4 (quad), 6 (hexa) or 8 (octo).
        darkening: as :class:`BuildingShadow`.
        penumbra: full penumbra width on the ground, metres; None: from the camera's height.
    """

    centre: tuple[float, float] = (0.0, 0.0)
    heading: float = 0.0
    span: float = 1.0
    arms: int = 4
    darkening: float = 0.55
    penumbra: float | None = None

    def __post_init__(self) -> None:
        _check('span', self.span, 1e-3, 1e3)
        _check('darkening', self.darkening, 0.0, 1.0)
        if self.arms not in (4, 6, 8):
            raise ValueError(f'arms must be 4, 6 or 8, got {self.arms}')
        if self.penumbra is not None:
            _check('penumbra', self.penumbra, 0.0, 1e3)


@dataclass(frozen=True)
class Legs:
    """The vehicle's landing-gear legs entering the image from its corners, near the lens.

    Each leg is a tapered bar from a corner toward the H's image centre (turned by its
    ``angles``); its length is solved so that all legs together cover ``h_fraction`` of the
    H's image area (of where the H would be, in a negative). Focused at the ground, the lens
    sees them through a defocus disk (pillbox PSF) of ``defocus_px`` radius. They move with the
    camera: no motion blur or rolling-shutter wobble on them.

    Attributes:
        corners: image corners they enter from: 0 top-left, 1 top-right, 2 bottom-right,
            3 bottom-left.
        angles: per leg, its direction off the line to the H centre, radians.
        width_px: width where a leg enters, pixels (it tapers to 60 % at its end).
        h_fraction: share of the H's image area they cover together, 0-1.
        defocus_px: radius of the defocus disk, pixels.
        style: ``dark`` (painted / carbon) or ``metallic`` (shaded tube with a highlight).
        radiance: the leg's base radiance (linear).
    """

    corners: tuple[int, ...] = (2,)
    angles: tuple[float, ...] = (0.0,)
    width_px: float = 40.0
    h_fraction: float = 0.05
    defocus_px: float = 4.0
    style: str = 'dark'
    radiance: float = 0.02

    def __post_init__(self) -> None:
        if not self.corners or len(self.corners) != len(self.angles) or \
                any(c not in (0, 1, 2, 3) for c in self.corners):
            raise ValueError('corners must be 0-3, one angle per corner')
        if self.style not in ('dark', 'metallic'):
            raise ValueError(f"style must be 'dark' or 'metallic', got {self.style!r}")
        _check('width_px', self.width_px, 0.5, 1e4)
        _check('h_fraction', self.h_fraction, 0.0, 1.0)
        _check('defocus_px', self.defocus_px, 0.0, 100.0)
        _check('radiance', self.radiance, 0.0, 10.0)


@dataclass(frozen=True)
class MotionBlur:
    """Camera motion during the exposure: a line (box) PSF, centred on the mid-exposure pose.

    Attributes:
        length_px: the image motion during the exposure, pixels.
        angle: its direction in the image, radians from +u toward +v.
    """

    length_px: float = 8.0
    angle: float = 0.0

    def __post_init__(self) -> None:
        _check('length_px', self.length_px, 0.0, 500.0)
        _check('angle', self.angle, -1e3, 1e3)


@dataclass(frozen=True)
class RollingShutter:
    """Rolling-shutter wobble: each row is read later, and the vibrating camera has moved.

    Row ``v`` is shifted by ``amplitude_px * sin(2 pi v / period_rows + phase)`` along +u (and
    ``amplitude_v_px`` times the same sine with ``phase_v`` along +v).

    Attributes:
        amplitude_px, amplitude_v_px: peak shifts, pixels.
        period_rows: rows per vibration period.
        phase, phase_v: radians.
    """

    amplitude_px: float = 2.0
    period_rows: float = 300.0
    phase: float = 0.0
    amplitude_v_px: float = 0.0
    phase_v: float = 0.0

    def __post_init__(self) -> None:
        _check('amplitude_px', self.amplitude_px, 0.0, 100.0)
        _check('amplitude_v_px', self.amplitude_v_px, 0.0, 100.0)
        _check('period_rows', self.period_rows, 2.0, 1e6)


@dataclass(frozen=True)
class Sensor:
    """Exposure and the sensor's response: gain, clipping, charge spill, shot and read noise.

    Attributes:
        exposure: factor on the scene's radiance (2-4: overexposed; 0.12-0.25: low light).
        bloom: share of the charge above full scale that spills into the neighbours.
        bloom_sigma_px: how far it spills (Gaussian standard deviation), pixels.
        full_well_e: electrons at full scale; None: no shot noise.
        read_noise_e: read noise, electrons (needs ``full_well_e``).
    """

    exposure: float = 1.0
    bloom: float = 0.0
    bloom_sigma_px: float = 3.0
    full_well_e: float | None = None
    read_noise_e: float = 0.0

    def __post_init__(self) -> None:
        _check('exposure', self.exposure, 1e-4, 1e4)
        _check('bloom', self.bloom, 0.0, 1.0)
        _check('bloom_sigma_px', self.bloom_sigma_px, 0.1, 200.0)
        _check('read_noise_e', self.read_noise_e, 0.0, 1e4)
        if self.full_well_e is not None:
            _check('full_well_e', self.full_well_e, 1.0, 1e8)
        elif self.read_noise_e:
            raise ValueError('read_noise_e needs full_well_e')


@dataclass(frozen=True)
class Effects:
    """Any combination of the effects (None: absent), applied in the order light takes.

    On the ground: weathered patches, worn paint, water and glint, shadows; then the lens
    distortion, motion blur and rolling shutter, the legs, the optical blur
    (``Imaging.blur_sigma``, here in linear light), the sensor; then the camera's tone curve
    (sRGB) and the rest of :class:`~helipad_pose.tools.render.Imaging` (grey, noise, JPEG).
    """

    weathered: WeatheredPatches | None = None
    worn: WornPaint | None = None
    wet: WetGlint | None = None
    building_shadow: BuildingShadow | None = None
    vehicle_shadow: VehicleShadow | None = None
    legs: Legs | None = None
    motion: MotionBlur | None = None
    rolling_shutter: RollingShutter | None = None
    sensor: Sensor | None = None

    @property
    def active(self) -> bool:
        """Whether any effect is set (an empty Effects renders as no effects at all)."""
        return any(getattr(self, f.name) is not None for f in fields(self))
