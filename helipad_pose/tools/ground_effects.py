# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Effects on the pad: weathered patches, worn paint, water and sun glint, cast shadows.

They act on the renderer's canvas (the ideal pinhole image before lens distortion) through
the marker-plane point each canvas pixel sees. Fields with a spatial pattern (patches, wear,
the vehicle's silhouette) are drawn on a raster of the pad (1/300 of the marker's size per
cell) and sampled per pixel; each is smoothed by the pixel's footprint on the ground, as the
pixel integrates it. The shadow edge and the glint are evaluated exactly per pixel.

Painting stays in the renderer's sRGB grey levels (what the plain renders do); the lighting
(water, shadows, glint) is applied in linear light, which :meth:`GroundEffects.shade` returns.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .camera_effects import srgb_decode, srgb_encode
from .effects import Effects, VehicleShadow
from ..core.marker import HMarker


#: Angular diameter of the sun, radians: the penumbra of an edge at height h is h times this.
SUN_DIAMETER_RAD = 0.0093
#: Opacity of a spinning rotor's disk (the blades' share of the disk, time-averaged).
ROTOR_OPACITY = 0.2
_RASTER_CELLS = 300       # raster cells per marker size


def penumbra_profile(u: np.ndarray) -> np.ndarray:
    """Return the share of the sun's disk hidden by a straight edge, 0-1.

    ``u`` is the signed distance from the edge in disk radii, positive into the shadow: the
    area of the unit disk on the far side of a chord at ``u`` over pi.
    """
    u = np.clip(u, -1.0, 1.0)
    return (np.pi - np.arccos(u) + u * np.sqrt(1.0 - u * u)) / np.pi


class GroundRaster:
    """A square raster of the marker plane: cell (row, col) centre at (x0 + col r, y1 - row r).

    Attributes:
        half: half the side of the square, metres (centred on the H).
        res: metres per cell.
        n: cells per side.
    """

    def __init__(self, half: float, res: float) -> None:
        self.half, self.res = float(half), float(res)
        self.n = int(math.ceil(2 * self.half / self.res)) + 1

    def to_cells(self, xy: np.ndarray) -> np.ndarray:
        """Return (x, y) metres as (col, row) cell coordinates."""
        xy = np.asarray(xy, float)
        return np.stack([(xy[..., 0] + self.half) / self.res,
                         (self.half - xy[..., 1]) / self.res], axis=-1)

    def fill(self, polys: list[np.ndarray], supersample: int = 4) -> np.ndarray:
        """Return the coverage (0-1 float32) of the union of polygons (metres), antialiased."""
        s = supersample
        mask = np.zeros((self.n * s, self.n * s), np.uint8)
        for p in polys:    # one call each: fillPoly's even-odd rule would cut overlaps out
            q = np.round((self.to_cells(p) * s + (s - 1) / 2.0) * 16).astype(np.int32)
            cv2.fillPoly(mask, [q], 255, lineType=cv2.LINE_8, shift=4)
        return cv2.resize(mask, (self.n, self.n), interpolation=cv2.INTER_AREA).astype(
            np.float32) / 255.0

    def noise(self, rng: np.random.Generator, scale: float, octaves: int = 1) -> np.ndarray:
        """Return smooth Gaussian noise of feature size ``scale`` metres (zero mean, unit std).

        Each further octave adds detail a third the size at half the amplitude (rough edges).
        """
        field = np.zeros((self.n, self.n), np.float32)
        for k in range(octaves):
            size = scale / 3 ** k
            cells = max(3, int(round(2 * self.half / size)) + 3)
            coarse = rng.normal(0.0, 0.5 ** k, (cells, cells)).astype(np.float32)
            field += cv2.resize(coarse, (self.n, self.n), interpolation=cv2.INTER_CUBIC)
        return (field - field.mean()) / max(float(field.std()), 1e-6)

    def sample(self, field: np.ndarray, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
        """Return ``field`` at the marker-plane points (gx, gy); 0 off the raster."""
        mx = ((gx + self.half) / self.res).astype(np.float32)
        my = ((self.half - gy) / self.res).astype(np.float32)
        return cv2.remap(field, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)

    def smooth(self, field: np.ndarray, sigma_m: float) -> np.ndarray:
        """Return ``field`` blurred by a Gaussian of ``sigma_m`` metres (none under a cell)."""
        sigma = sigma_m / self.res
        return cv2.GaussianBlur(field, (0, 0), sigma) if sigma > 0.5 else field


def soft_threshold(field: np.ndarray, level: float, softness: float = 0.25) -> np.ndarray:
    """Return 1 where ``field`` is well above ``level``, 0 well below, a ramp between."""
    return np.clip((field - level) / softness + 0.5, 0.0, 1.0).astype(np.float32)


def vehicle_silhouette(shadow: VehicleShadow) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Return the multicopter seen from above: (opaque polygons, rotor disks), metres.

    Body, arms to the motors, motors and two skids are opaque; the rotor disks let most light
    through (:data:`ROTOR_OPACITY`).
    """
    s = shadow.span
    c = np.asarray(shadow.centre, float)
    rot = np.array([[math.cos(shadow.heading), -math.sin(shadow.heading)],
                    [math.sin(shadow.heading), math.cos(shadow.heading)]])

    def place(p: np.ndarray) -> np.ndarray:
        return p @ rot.T + c

    def bar(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]]) * w / 2
        return np.array([a + n, b + n, b - n, a - n])

    def disk(centre: np.ndarray, r: float) -> np.ndarray:
        a = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        return centre + r * np.column_stack([np.cos(a), np.sin(a)])

    rotor_r, motor_r = 0.16 * s, 0.34 * s
    opaque = [bar(np.array([-0.11 * s, 0.0]), np.array([0.11 * s, 0.0]), 0.16 * s)]
    rotors = []
    for k in range(shadow.arms):
        a = 2 * np.pi * (k + 0.5) / shadow.arms
        m = motor_r * np.array([math.cos(a), math.sin(a)])
        opaque += [bar(np.zeros(2), m, 0.035 * s), disk(m, 0.04 * s)]
        rotors.append(disk(m, rotor_r))
    for y in (-0.12 * s, 0.12 * s):
        opaque.append(bar(np.array([-0.2 * s, y]), np.array([0.2 * s, y]), 0.02 * s))
    return [place(p) for p in opaque], [place(p) for p in rotors]


def vehicle_opacity(raster: GroundRaster, shadow: VehicleShadow) -> np.ndarray:
    """Return how much sunlight the vehicle blocks on each raster cell (sharp), 0-1."""
    opaque, rotors = vehicle_silhouette(shadow)
    return 1.0 - (1.0 - raster.fill(opaque)) * (1.0 - ROTOR_OPACITY * raster.fill(rotors))


def vehicle_shadow_coverage(marker: HMarker, shadow: VehicleShadow) -> float:
    """Return the share of the H's area the vehicle's shadow darkens (opacity-weighted)."""
    raster = GroundRaster(0.5 * math.hypot(marker.height, marker.width) + shadow.span,
                          marker.size / 150)
    h = raster.fill([marker.polygon()])
    return float((h * vehicle_opacity(raster, shadow)).sum() / max(h.sum(), 1e-9))


class GroundEffects:
    """The ground effects of one render, evaluated on its canvas.

    Args:
        effects: what to apply (its ground part).
        marker: the scene's marker (centre of the raster; the H the wear acts on).
        pad_half: half the pad's side, metres (the raster covers the pad).
        K: canvas intrinsics; rotation, translation: marker -> camera.
        shape: canvas (rows, cols); sky: canvas pixels that see no ground.
        rng: the effects' own random stream.
    """

    def __init__(self, effects: Effects, marker: HMarker, pad_half: float, K: np.ndarray,
                 rotation: np.ndarray, translation: np.ndarray, shape: tuple[int, int],
                 sky: np.ndarray, rng: np.random.Generator) -> None:
        self.fx, self.marker, self.rng, self.sky = effects, marker, rng, sky
        R, t = np.asarray(rotation, float), np.asarray(translation, float)
        self.camera_centre = -R.T @ t           # marker frame
        self._view = (np.asarray(K, float), R, t, shape)
        self._coords: tuple[np.ndarray, np.ndarray] | None = None
        # The ground a pixel sees near the H, metres across its longer side.
        tilt_cos = max(abs(float(R[:, 2] @ t)) / float(np.linalg.norm(t)), 0.2)
        self.footprint = float(np.linalg.norm(t)) / K[0, 0] / tilt_cos
        self.raster = GroundRaster(pad_half, marker.size / _RASTER_CELLS)
        self.paint = np.zeros(shape, np.float32)   # paint coverage (the wet pad's paint)
        self.h_cov: np.ndarray | None = None
        self.measured: dict[str, float] = {}

    @property
    def gx(self) -> np.ndarray:
        """Marker-plane x each canvas pixel sees, metres (far away for the sky)."""
        return self._ground_points()[0]

    @property
    def gy(self) -> np.ndarray:
        """Marker-plane y each canvas pixel sees, metres."""
        return self._ground_points()[1]

    def _ground_points(self) -> tuple[np.ndarray, np.ndarray]:
        if self._coords is None:
            K, R, t, (rows, cols) = self._view
            vv, uu = np.mgrid[0:rows, 0:cols].astype(np.float64)
            Kinv = np.linalg.inv(K)
            rx = Kinv[0, 0] * uu + Kinv[0, 1] * vv + Kinv[0, 2]
            ry = Kinv[1, 1] * vv + Kinv[1, 2]
            n = R[:, 2]
            with np.errstate(divide='ignore', invalid='ignore'):
                depth = float(n @ t) / (n[0] * rx + n[1] * ry + n[2])
            depth[self.sky] = 0.0
            # The marker-plane point: R^T (depth * ray - t), its x and y rows.
            px, py, pz = rx * depth - t[0], ry * depth - t[1], depth - t[2]
            gx = (R[0, 0] * px + R[1, 0] * py + R[2, 0] * pz).astype(np.float32)
            gy = (R[0, 1] * px + R[1, 1] * py + R[2, 1] * pz).astype(np.float32)
            gx[self.sky] = 1e6
            gy[self.sky] = 1e6
            self._coords = (gx, gy)
        return self._coords

    def _field(self, field: np.ndarray) -> np.ndarray:
        """Return a raster field smoothed by the pixel footprint, sampled on the canvas."""
        return self.raster.sample(self.raster.smooth(field, 0.4 * self.footprint), self.gx,
                                  self.gy)

    def paint_layer(self, name: str, canvas: np.ndarray, cov: np.ndarray,
                    colour: tuple[int, int, int], polys: list[np.ndarray]) -> None:
        """Paint one scene layer onto ``canvas`` with this render's effects.

        ``cov`` is its coverage of the canvas, ``polys`` its polygons (metres). Paint wears
        on the H and on the decoy markings that stand in for it in negatives.
        """
        col = np.asarray(colour, np.float32)
        if name in ('h', 'decoy') and self.fx.worn is not None:
            self._worn(canvas, cov, col, polys, name == 'h')
        else:
            canvas += cov[..., None] * (col - canvas)
        if name == 'pad' and self.fx.weathered is not None:
            self._patches(canvas, cov)
        if name != 'pad':
            self.paint += cov * (1.0 - self.paint)

    def _patches(self, canvas: np.ndarray, pad_cov: np.ndarray) -> None:
        p = self.fx.weathered
        noise = self.raster.noise(self.rng, p.scale, octaves=2)
        level = float(np.quantile(noise, 1.0 - p.fraction)) if p.fraction > 0 else np.inf
        mask = self._field(soft_threshold(noise, level)) * pad_cov
        # Weathered concrete is not flat either: +-4 % in reflectance.
        shade = 1.0 + 0.04 * self._field(self.raster.noise(self.rng, p.scale / 4))
        tone = srgb_encode(srgb_decode(np.float32(p.level / 255.0)) * shade) * 255.0
        canvas += mask[..., None] * (tone[..., None] - canvas)

    def _worn(self, canvas: np.ndarray, cov: np.ndarray, col: np.ndarray,
              polys: list[np.ndarray], is_h: bool) -> None:
        w, r = self.fx.worn, self.raster
        h = r.fill(polys)
        inside = cv2.distanceTransform((h > 0.5).astype(np.uint8), cv2.DIST_L2, 5) * r.res
        interior, band = inside > w.edge_margin, (inside > 0) & (inside <= w.edge_margin)
        spots = r.noise(self.rng, w.spot_scale, octaves=2)
        bare = np.zeros_like(spots)
        if w.bare > 0 and interior.any():
            share = min(1.0, w.bare * float(h.sum()) / float(interior.sum()))
            bare = soft_threshold(spots, float(np.quantile(spots[interior], 1 - share))) \
                * interior
        if w.edge_chips > 0 and band.any():
            chips = r.noise(self.rng, w.spot_scale / 2, octaves=2)
            level = float(np.quantile(chips[band], 1 - w.edge_chips))
            bare = np.maximum(bare, soft_threshold(chips, level) * band)
        bare = r.smooth(bare, 0.1 * w.spot_scale)
        if is_h:
            self.measured['h_bare'] = float((bare * h).sum() / max(h.sum(), 1e-9))
        mottle = np.clip(1.0 + w.mottle * r.noise(self.rng, w.mottle_scale, octaves=3), 0.2, 2.0)
        lin = srgb_decode(col / 255.0)
        m = self._field(mottle)[..., None]
        m[self.sky] = 1.0
        paint = srgb_encode(np.clip(lin * m, 0.0, 1.0)) * 255.0
        keep = cov * (1.0 - self._field(bare))
        canvas += keep[..., None] * (paint - canvas)

    def shade(self, canvas: np.ndarray) -> np.ndarray:
        """Return the painted canvas (sRGB levels) in linear light, with water and shadows."""
        lin = srgb_decode(canvas / 255.0)
        lit = np.ones(self.gx.shape, np.float32)       # the share of sunlight that arrives
        diffuse = np.ones(self.gx.shape, np.float32)   # factor on the diffuse radiance
        b = self.fx.building_shadow
        if b is not None:
            occ = self._edge_occlusion(b.angle, b.offset, b.penumbra)
            diffuse *= 1.0 - b.darkening * occ
            lit *= 1.0 - occ
            self._measure('h_building_shadow', occ)
        v = self.fx.vehicle_shadow
        if v is not None:
            pen = v.penumbra if v.penumbra is not None else \
                max(float(self.camera_centre[2]), 0.0) * SUN_DIAMETER_RAD
            # The disk profile's spread across an edge: a quarter of the full penumbra.
            occ = self.raster.sample(self.raster.smooth(
                vehicle_opacity(self.raster, v), math.hypot(pen / 4, 0.4 * self.footprint)),
                self.gx, self.gy)
            diffuse *= 1.0 - v.darkening * occ
            lit *= 1.0 - occ
            self._measure('h_vehicle_shadow', occ)
        w = self.fx.wet
        if w is not None:
            diffuse *= (1.0 - self.paint) * w.darkening + self.paint * w.paint_darkening
        diffuse[self.sky] = 1.0
        lin *= diffuse[..., None]
        if w is not None:
            glint = self._glint(w) * lit
            glint[self.sky] = 0.0
            lin += glint[..., None]
            self._measure('h_glint', (glint > 0.5).astype(np.float32))
        return lin

    def _edge_occlusion(self, angle: float, offset: float, penumbra: float) -> np.ndarray:
        """Return the shadow of a straight edge on the canvas (0 sunlit - 1 umbra)."""
        d = (-math.sin(angle) * self.gx + math.cos(angle) * self.gy - offset).astype(np.float32)
        d[self.sky] = 0.0
        # A pixel integrates the profile over its footprint across the edge.
        gy_, gx_ = np.gradient(d)
        across = np.hypot(gx_, gy_)
        radius = np.sqrt((penumbra / 2) ** 2 + (0.5 * across) ** 2) + 1e-9
        occ = penumbra_profile(d / radius).astype(np.float32)
        occ[self.sky] = 0.0
        return occ

    def _glint(self, w) -> np.ndarray:
        """Return the specular lobe's radiance on the canvas (linear)."""
        c = self.camera_centre
        p = np.array([w.point[0], w.point[1], 0.0]) - c
        sun = np.array([p[0], p[1], -p[2]]) / np.linalg.norm(p)
        vx, vy, vz = self.gx - c[0], self.gy - c[1], np.float32(-c[2])
        norm = np.sqrt(vx * vx + vy * vy + vz * vz)
        cos = (vx * sun[0] + vy * sun[1] - vz * sun[2]) / norm
        theta = np.arccos(np.clip(cos, -1.0, 1.0))
        return (w.peak * np.exp(-0.5 * (theta / math.radians(w.lobe_deg)) ** 2)).astype(
            np.float32)

    def _measure(self, name: str, field: np.ndarray) -> None:
        if self.h_cov is not None:
            self.measured[name] = float((field * self.h_cov).sum() / max(self.h_cov.sum(),
                                                                         1e-9))
