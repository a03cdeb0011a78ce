# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Synthetic images of an H marking on a helipad, with exact ground truth.

The project's own renderer, for tests, bags and benchmarks. Everything is deterministic from a
seed. The scene is the marker plane (z = 0 of the marker frame, metres): textured ground, a pad,
the touchdown/positioning circle, perimeter lines parallel to the H edges, the H, and optional
distractor letters. Polygons are rasterised with supersampling (antialiasing by coverage), the
ideal pinhole image is warped through the lens distortion of the camera, then optical and motion
blur, gain, noise and JPEG are applied. Real-light effects (:mod:`.effects`: overexposure,
glint, legs, shadows, low light, worn paint, motion blur, rolling shutter) are optional and
change no plain render.

Ground truth is ``camera_R_marker`` / ``camera_t_marker`` (marker frame -> camera optical
frame) and the exact pixel positions (distorted) of the 12 corners and 16 grid points.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import threading

import cv2
import numpy as np

from .camera_effects import camera_stage, srgb_encode
from .effects import Effects
from .ground_effects import GroundEffects
from .ground_texture import ground_texture
from .markings import letters, rect, ring, t_polygon, tag_layers, x_polygon
from ..core.camera import Camera
from ..core.frames import rot_x, rot_z
from ..core.marker import grid_to_corners, HMarker


_SUPERSAMPLE = 8
#: Scene.decoy values: markings painted instead of (or beside) the H, for negatives.
DECOYS = ('X', 'T')


@dataclass(frozen=True)
class Scene:
    """What is on the ground, and how it looks. Colours are BGR, 0-255.

    ``polarity='light'`` is the ICAO marking (white H on a dark pad); ``'dark'`` a printed pad
    (dark H on a light pad). ``decoy`` paints an 'X' or a 'T' of the H's size and strokes at
    its place (with ``show_h=False``: a negative that looks like a marking).
    """

    marker: HMarker = field(default_factory=HMarker)
    polarity: str = 'light'
    pad_half_size: float | None = None        # metres; default 1.6 × the marker's half diagonal
    circle: bool = True                        # touchdown/positioning circle around the H
    perimeter: bool = True                     # square perimeter lines parallel to the H edges
    letters: bool = False                      # distractor letters/bars next to the pad
    show_h: bool = True                        # False renders a negative (everything but the H)
    texture: str = 'grass'                     # 'grass', 'asphalt', 'smooth', 'flat'
    h_colour: tuple[int, int, int] | None = None
    pad_colour: tuple[int, int, int] | None = None
    decoy: str | None = None
    pad: bool = True                           # False: no pad square (a sheet on the ground)
    #: A square fiducial printed on a white sheet at the marker's place: its cells with the
    #: black border (1 = ink), and the black square's side, metres (see markings.tag_layers).
    tag: tuple[tuple[int, ...], ...] | None = None
    tag_side: float = 1.0

    def __post_init__(self) -> None:
        if self.decoy is not None and self.decoy not in DECOYS:
            raise ValueError(f'decoy must be one of {DECOYS} or None, got {self.decoy!r}')


@dataclass(frozen=True)
class Imaging:
    """Sensor effects applied after projection."""

    blur_sigma: float = 0.0        # Gaussian optical blur, pixels
    motion_blur: float = 0.0       # length of a linear motion blur, pixels
    motion_angle: float = 0.0      # its direction, radians
    noise_sigma: float = 0.0       # additive Gaussian noise, grey levels (0-255)
    gain: float = 1.0              # multiplies the image (exposure)
    offset: float = 0.0            # added after the gain, grey levels
    jpeg_quality: int | None = None
    colour: bool = False           # BGR output; grey otherwise


@dataclass
class Rendered:
    """A rendered image and its exact ground truth."""

    image: np.ndarray
    camera: Camera
    rotation: np.ndarray          # camera_R_marker
    translation: np.ndarray       # H centre in the camera optical frame, metres
    corners: np.ndarray           # (12, 2) raw-image pixels, HMarker.corners order
    grid: np.ndarray              # (4, 4, 2) raw-image pixels of A_i ∩ B_j
    visible: bool                 # every corner inside the image
    #: What the effects did, measured on this render (shares of the H's area: ``legs_h``,
    #: ``h_clipped``, ``h_bare``, ``h_building_shadow``, ``h_vehicle_shadow``, ``h_glint``;
    #: ``clipped``: of the image). Empty without effects.
    measured: dict[str, float] = field(default_factory=dict)

    @property
    def span_px(self) -> float:
        """Largest extent of the H outline in the image, pixels."""
        return float(np.max(np.ptp(self.corners, axis=0)))


def look_at_pose(distance: float, tilt_deg: float, azimuth_deg: float = 0.0,
                 roll_deg: float = 0.0, offset: tuple[float, float] = (0.0, 0.0),
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Camera pose that sees the H centre at ``distance`` metres, ``tilt_deg`` off the vertical.

    ``tilt_deg = 0`` looks straight down with image up = marker +y rotated by ``azimuth_deg``;
    ``roll_deg`` turns the camera about its optical axis; ``offset`` = (x, y) normalized image
    coordinates where the H centre appears (0, 0 = principal point).

    Returns:
        (camera_R_marker, camera_t_marker).
    """
    R = rot_z(np.radians(roll_deg)) @ rot_x(-np.radians(tilt_deg)) @ np.diag([1.0, -1.0, -1.0]) \
        @ rot_z(np.radians(azimuth_deg))
    ray = np.array([offset[0], offset[1], 1.0])
    t = distance * ray / np.linalg.norm(ray)
    return R, t


def _clip_near(poly_c: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a 3D polygon (camera frame) against the plane z = near."""
    out = []
    n = len(poly_c)
    for k in range(n):
        a, b = poly_c[k], poly_c[(k + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            s = (near - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


def pad_half_size(scene: Scene) -> float:
    """Return half the pad's side, metres."""
    mk = scene.marker
    return scene.pad_half_size or 1.75 * (0.5 * np.hypot(mk.height, mk.width))


def _layers(scene: Scene, rng: np.random.Generator):
    """(name, colour BGR, [convex-or-simple polygons in metres]) in painting order."""
    mk = scene.marker
    half_diag = 0.5 * np.hypot(mk.height, mk.width)
    pad = pad_half_size(scene)
    light = scene.polarity == 'light'
    pad_col = scene.pad_colour or ((60, 62, 58) if light else (235, 235, 232))
    h_col = scene.h_colour or ((238, 240, 240) if light else (30, 30, 34))
    layers = [('pad', pad_col, [rect(-pad, -pad, pad, pad)])] if scene.pad else []
    if scene.circle:
        r_in = 1.15 * half_diag  # the H sits inside the circle with clearance, as painted
        width = 0.1 * mk.size
        circ_col = (40, 200, 230) if light else (40, 40, 40)
        layers.append(('circle', circ_col, ring(r_in, r_in + width)))
    if scene.perimeter:
        wp = 0.08 * mk.size
        pcol = (235, 235, 235) if light else (40, 40, 40)
        e = pad - 0.05 * mk.size
        layers.append(('perimeter', pcol, [rect(-e, e - wp, e, e), rect(-e, -e, e, -e + wp),
                                           rect(-e, -e, -e + wp, e), rect(e - wp, -e, e, e)]))
    if scene.letters:
        layers.append(('letters', h_col, letters(mk, pad, rng)))
    if scene.decoy is not None:
        layers.append(('decoy', h_col, [x_polygon(mk) if scene.decoy == 'X'
                                        else t_polygon(mk)]))
    if scene.tag is not None:
        colours = {'sheet': (235, 235, 232), 'ink': (30, 30, 34), 'paper': (235, 235, 232)}
        layers += [(name, colours[name], polys)
                   for name, polys in tag_layers(scene.tag, scene.tag_side)]
    if scene.show_h:
        layers.append(('h', h_col, [mk.polygon()]))
    return layers


def _rasterise(polys_px: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray | None:
    """Coverage (0..1 float32) of polygons given in ideal pixels, by supersampling their bbox."""
    boxed = _rasterise_box(polys_px, shape)
    if boxed is None:
        return None
    small, (y0, y1, x0, x1) = boxed
    cov = np.zeros(shape, np.float32)
    cov[y0:y1, x0:x1] = small
    return cov


def _rasterise_box(polys_px: list[np.ndarray], shape: tuple[int, int],
                   ) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """Return the coverage within the polygons' bounding box, and the box (y0, y1, x0, x1)."""
    h, w = shape
    pts = [p for p in polys_px if len(p) >= 3]
    if not pts:
        return None
    allp = np.vstack(pts)
    x0 = int(np.clip(np.floor(allp[:, 0].min()) - 1, 0, w))
    x1 = int(np.clip(np.ceil(allp[:, 0].max()) + 2, 0, w))
    y0 = int(np.clip(np.floor(allp[:, 1].min()) - 1, 0, h))
    y1 = int(np.clip(np.ceil(allp[:, 1].max()) + 2, 0, h))
    if x1 <= x0 or y1 <= y0:
        return None
    S = _SUPERSAMPLE
    # Cap the supersampled area; big close-up layers need less supersampling anyway.
    while S > 2 and (x1 - x0) * (y1 - y0) * S * S > 6e7:
        S //= 2
    mask = np.zeros(((y1 - y0) * S, (x1 - x0) * S), np.uint8)
    shift = 4
    # Pixel centre (u, v) covers [u-0.5, u+0.5]; subsample k centre at (k + 0.5)/S - 0.5.
    polys_i = [np.round(((p - [x0, y0]) * S + (S - 1) / 2.0) * (1 << shift)).astype(np.int32)
               for p in pts]
    clipped = [np.clip(p, -(1 << 28), 1 << 28) for p in polys_i]
    cv2.fillPoly(mask, clipped, 255, lineType=cv2.LINE_8, shift=shift)
    small = cv2.resize(mask, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    return small.astype(np.float32) / 255.0, (y0, y1, x0, x1)


#: Raw-to-canvas sampling maps of the last few cameras (undistorting every pixel is most of
#: a distorted render's time; a benchmark renders many frames with one lens).
_CANVAS_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray | None, int, int]] = {}
_CANVAS_LOCK = threading.Lock()


def _canvas(camera: Camera) -> tuple[np.ndarray, np.ndarray | None, int, int]:
    """Return (lo, raw-to-canvas map or None, canvas width, canvas height) for a camera.

    The ideal (undistorted) canvas is large enough for every raw pixel's undistorted
    position; its pixel (0, 0) is the ideal pixel ``lo``.
    """
    W, H = camera.width, camera.height
    key = (camera.K.tobytes(), camera.D.tobytes(), camera.distortion_model, W, H)
    with _CANVAS_LOCK:
        cached = _CANVAS_CACHE.get(key)
    if cached is not None:
        return cached
    if camera.has_distortion:
        uu, vv = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        ideal = camera.pixels_to_ideal(np.stack([uu.ravel(), vv.ravel()], axis=1))
        lo = np.floor(ideal.min(axis=0)) - 2
        hi = np.ceil(ideal.max(axis=0)) + 2
        lo = np.maximum(lo, [-W, -H])
        hi = np.minimum(hi, [2 * W, 2 * H])
        map_xy = (ideal - lo).astype(np.float32).reshape(H, W, 2)
    else:
        lo, hi = np.array([0.0, 0.0]), np.array([W - 1.0, H - 1.0])
        map_xy = None
    out = (lo, map_xy, int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1)
    with _CANVAS_LOCK:    # the simulated camera renders in threads of its own
        if len(_CANVAS_CACHE) >= 6:
            _CANVAS_CACHE.pop(next(iter(_CANVAS_CACHE)))
        _CANVAS_CACHE[key] = out
    return out


def _to_raw(canvas: np.ndarray, map_xy: np.ndarray | None, W: int, H: int) -> np.ndarray:
    """Lens distortion: sample the ideal canvas at each raw pixel's undistorted position."""
    if map_xy is None:
        return canvas[:H, :W]
    return cv2.remap(canvas, map_xy[..., 0], map_xy[..., 1], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _project_polys(polys: list[np.ndarray], R: np.ndarray, t: np.ndarray,
                   K: np.ndarray) -> list[np.ndarray]:
    """Return marker-plane polygons (metres) in canvas pixels, clipped before the camera."""
    polys_px = []
    for p in polys:
        P = np.column_stack([p, np.zeros(len(p))]) @ R.T + t
        P = _clip_near(P, 1e-3)
        if len(P) < 3:
            continue
        q = P @ K.T
        polys_px.append(q[:, :2] / q[:, 2:3])
    return polys_px


def _ground(camera: Camera, R: np.ndarray, t: np.ndarray, scene: Scene,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (textured ground on the canvas, BGR float32; sky mask; canvas K)."""
    lo, _, cw, ch = _canvas(camera)
    K = camera.K.copy()
    K[0, 2] -= lo[0]
    K[1, 2] -= lo[1]
    # Ground: a homography from the marker plane to the canvas, tileable texture.
    Hm = K @ np.column_stack([R[:, 0], R[:, 1], t])
    tex = ground_texture(scene.texture, rng)
    metres_per_tile = 8.0 * scene.marker.size / 3.0
    T = np.array([[tex.shape[1] / metres_per_tile, 0, tex.shape[1] / 2],
                  [0, -tex.shape[0] / metres_per_tile, tex.shape[0] / 2], [0, 0, 1]])
    canvas_from_tex = Hm @ np.linalg.inv(T)
    canvas = cv2.warpPerspective(tex, canvas_from_tex, (cw, ch), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_WRAP)
    # Rays that miss the ground (above the horizon) see a sky.
    Kinv = np.linalg.inv(K)
    uu, vv = np.meshgrid(np.arange(cw, dtype=np.float32), np.arange(ch, dtype=np.float32))
    n_cam = R[:, 2]  # marker normal in the camera frame
    rx = Kinv[0, 0] * uu + Kinv[0, 1] * vv + Kinv[0, 2]
    ry = Kinv[1, 1] * vv + Kinv[1, 2]
    denom = n_cam[0] * rx + n_cam[1] * ry + n_cam[2]
    # The ray hits the plane at depth s = (n·t)/(n·ray) > 0 only when n·ray has the sign of n·t.
    sky = (denom * float(n_cam @ t)) <= 1e-9
    canvas[sky] = (215, 200, 180)
    return canvas, sky, K


def _sensor(img: np.ndarray, imaging: Imaging, rng: np.random.Generator) -> np.ndarray:
    """Apply ``imaging`` to a raw image in grey levels (float, BGR or already grey); uint8."""
    if imaging.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), imaging.blur_sigma)
    if imaging.motion_blur > 1:
        n = int(np.ceil(imaging.motion_blur)) | 1
        k = np.zeros((n, n), np.float32)
        c = n // 2
        d = np.array([np.cos(imaging.motion_angle), np.sin(imaging.motion_angle)])
        for s in np.linspace(-imaging.motion_blur / 2, imaging.motion_blur / 2, 4 * n):
            x, y = c + s * d
            k[int(round(y)), int(round(x))] += 1
        img = cv2.filter2D(img, -1, k / k.sum())
    if not imaging.colour and img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    img = img * imaging.gain + imaging.offset
    if imaging.noise_sigma > 0:
        img = img + rng.normal(0, imaging.noise_sigma, img.shape).astype(np.float32)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if imaging.jpeg_quality is not None:
        ok, buf = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, int(imaging.jpeg_quality)])
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    return img


def render(camera: Camera, rotation: np.ndarray, translation: np.ndarray,
           scene: Scene = Scene(), imaging: Imaging = Imaging(), seed: int = 0,
           effects: Effects | None = None) -> Rendered:
    """Render the scene seen by ``camera`` with the marker at (``rotation``, ``translation``).

    Args:
        camera: intrinsics, distortion and image size (width, height must be set).
        rotation: ``camera_R_marker`` (3, 3).
        translation: H centre in the camera optical frame, metres.
        scene, imaging: what is on the ground and how the sensor degrades it.
        seed: seeds the texture, the distractors and the noise (the effects draw from a
            stream of their own, so a render with effects has the same texture and noise).
        effects: real-light effects (see :class:`~helipad_pose.tools.effects.Effects`); with
            any, the image is formed in linear light and ``imaging.blur_sigma`` blurs there.

    Returns:
        The image (uint8, grey (H, W) or BGR (H, W, 3)) with exact ground truth.
    """
    rng = np.random.default_rng(seed)
    R = np.asarray(rotation, dtype=float)
    t = np.asarray(translation, dtype=float)
    W, H = camera.width, camera.height
    if W <= 0 or H <= 0:
        raise ValueError('camera width and height must be set to render')
    canvas, sky, K = _ground(camera, R, t, scene, rng)
    _, map_xy, _, _ = _canvas(camera)
    fx = effects if effects is not None and effects.active else None
    ground = None
    if fx is not None:
        fx_rng = np.random.default_rng([seed, 0xEFFEC7])
        ground = GroundEffects(fx, scene.marker, pad_half_size(scene), K, R, t, sky.shape, sky,
                               fx_rng)
        h_cov = _rasterise(_project_polys([scene.marker.polygon()], R, t, K), sky.shape)
        ground.h_cov = np.zeros(sky.shape, np.float32) if h_cov is None else h_cov
        ground.h_cov[sky] = 0

    for name, colour, polys in _layers(scene, rng):
        boxed = _rasterise_box(_project_polys(polys, R, t, K), sky.shape)
        if boxed is None:
            continue
        small, (y0, y1, x0, x1) = boxed
        small[sky[y0:y1, x0:x1]] = 0
        if ground is not None:
            cov = np.zeros(sky.shape, np.float32)
            cov[y0:y1, x0:x1] = small
            ground.paint_layer(name, canvas, cov, colour, polys)
        else:  # outside the box the layer covers nothing: the canvas stays as it is there
            sub = canvas[y0:y1, x0:x1]
            sub += small[..., None] * (np.asarray(colour, np.float32) - sub)

    measured: dict[str, float] = {}
    if ground is None:
        img = _sensor(_to_raw(canvas, map_xy, W, H), imaging, rng)
    else:
        lin = _to_raw(ground.shade(canvas), map_xy, W, H)
        if not imaging.colour:
            # A monochrome sensor: one sample (one noise draw) of the grey radiance per pixel.
            lin = cv2.cvtColor(lin, cv2.COLOR_BGR2GRAY)
        h_mask = _to_raw(ground.h_cov, map_xy, W, H)
        lin, measured = camera_stage(lin, fx, imaging.blur_sigma, h_mask,
                                     camera.project(t[None])[0], fx_rng)
        measured.update(ground.measured)
        img = _sensor(srgb_encode(lin) * 255.0, replace(imaging, blur_sigma=0.0), rng)

    Xc = scene.marker.grid_points @ R.T + t
    grid = camera.project(Xc).reshape(4, 4, 2) if np.all(Xc[:, 2] > 0) else \
        np.full((4, 4, 2), np.nan)
    corners = grid_to_corners(grid)
    visible = bool(np.all(np.isfinite(corners)) and np.all(corners >= 0)
                   and np.all(corners[:, 0] <= W - 1) and np.all(corners[:, 1] <= H - 1))
    return Rendered(img, camera, R, t, corners, grid, visible, measured)


def random_view(rng: np.random.Generator, camera: Camera, distance: tuple[float, float],
                tilt: tuple[float, float], margin: float = 0.1,
                ) -> tuple[np.ndarray, np.ndarray]:
    """Return a random look-at pose with the H centre somewhere inside the central image area."""
    d = rng.uniform(*distance)
    tl = rng.uniform(*tilt)
    az = rng.uniform(-180, 180)
    roll = rng.uniform(-20, 20)
    half_w = (camera.width / 2) / camera.fx * (1 - 2 * margin) * 0.5
    half_h = (camera.height / 2) / camera.fy * (1 - 2 * margin) * 0.5
    off = (rng.uniform(-half_w, half_w), rng.uniform(-half_h, half_h))
    return look_at_pose(d, tl, az, roll, off)
