# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The renderer's real-light effects, measured on the renders they make.

Each effect is checked by what it must do to the image (the clipped share, a shadow's
darkening and penumbra width, the share of the H the legs cover, the rows' shifts, the noise
the sensor model predicts) and by what it must not do: move the H (the ground truth of a render
is the same with and without effects) or change a plain render.
"""

import math

import cv2
from helipad_pose import Camera, HMarker
from helipad_pose.tools.camera_effects import line_psf, row_shifts, srgb_decode, srgb_encode
from helipad_pose.tools.conditions import condition_frame, CONDITIONS, frame, in_view
from helipad_pose.tools.effects import (BuildingShadow, Effects, Legs, MotionBlur,
                                        RollingShutter, Sensor, VehicleShadow,
                                        WeatheredPatches, WetGlint, WornPaint)
from helipad_pose.tools.ground_effects import penumbra_profile, vehicle_shadow_coverage
from helipad_pose.tools.markings import t_polygon, x_polygon
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import pytest


CAM = Camera.from_fov(640, 480, 60.0)
MARKER = HMarker()
#: A plain scene: flat ground, the pad and the H only (uniform areas to measure on).
PLAIN = Scene(texture='flat', circle=False, perimeter=False)


def _overhead(distance=10.0, azimuth=0.0):
    """Return a view straight down, image up = marker +y turned by ``azimuth``."""
    return look_at_pose(distance, 0.0, azimuth)


def _h_mask(R, t, erode_px=0, polygon=None):
    """Return the H's (or ``polygon``'s) pixels in a CAM image, eroded by ``erode_px``."""
    poly = MARKER.polygon() if polygon is None else polygon
    px = CAM.project(np.column_stack([poly, np.zeros(len(poly))]) @ R.T + t)
    mask = np.zeros((CAM.height, CAM.width), np.uint8)
    cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 1, shift=4)
    if erode_px > 0:
        mask = cv2.erode(mask, np.ones((2 * erode_px + 1,) * 2, np.uint8))
    elif erode_px < 0:
        mask = cv2.dilate(mask, np.ones((-2 * erode_px + 1,) * 2, np.uint8))
    return mask.astype(bool)


def _linear(img):
    return srgb_decode(img.astype(np.float32) / 255.0)


def test_an_empty_effects_renders_the_plain_image_bit_for_bit():
    R, t = look_at_pose(12.0, 30.0, 20.0, 5.0, (0.05, 0.02))
    plain = render(CAM, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3), seed=4)
    empty = render(CAM, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3), seed=4,
                   effects=Effects())
    assert np.array_equal(plain.image, empty.image) and empty.measured == {}


def test_the_tone_curve_round_trips_and_is_srgb():
    v = np.linspace(0, 1, 1001, dtype=np.float32)
    assert np.abs(srgb_encode(srgb_decode(v)) - v).max() < 1e-5
    assert srgb_decode(np.float32(0.5)) == pytest.approx(0.2140, abs=1e-4)
    assert srgb_decode(np.float32(0.04)) == pytest.approx(0.04 / 12.92, rel=1e-5)


@pytest.mark.parametrize('name', [c for c in CONDITIONS if c != 'none'])
def test_no_effect_moves_the_h(name):
    """Check that a condition's render has the same ground truth as the plain frame."""
    f = frame(3)
    plain = render(f.camera, f.rotation, f.translation, f.scene, f.imaging, f.seed)
    fx = condition_frame(name, 3)
    for a, b in ((plain.rotation, fx.rotation), (plain.translation, fx.translation),
                 (plain.corners, fx.corners), (plain.grid, fx.grid)):
        assert np.array_equal(a, b)
    assert fx.visible and fx.measured


def test_overexposure_clips_the_h_and_the_patches_but_not_the_dark_pad():
    R, t = _overhead()
    patches = WeatheredPatches(fraction=0.3, level=200.0, scale=0.5)
    fx = Effects(weathered=patches, sensor=Sensor(exposure=3.0))
    r = render(CAM, R, t, PLAIN, Imaging(), seed=2, effects=fx)
    h = _h_mask(R, t, erode_px=2)
    assert (r.image[h] == 255).mean() > 0.99
    assert r.measured['h_clipped'] > 0.97
    # The pad around the H: patches (200 grey, linear 0.58 x 3) clip, the rest does not
    # (60 grey: linear 0.045 x 3 = 0.13, grey 101).
    pad = _h_mask(R, t, erode_px=-30, polygon=np.array([[-2.9, -2.9], [2.9, -2.9],
                                                        [2.9, 2.9], [-2.9, 2.9]])) \
        & ~_h_mask(R, t, erode_px=-6)
    clipped = (r.image[pad] == 255).mean()
    assert 0.2 < clipped < 0.4, clipped
    bare = r.image[pad][r.image[pad] < 200]
    assert abs(np.median(bare) - 255 * srgb_encode(srgb_decode(60 / 255) * 3.0)) < 4


def test_bloom_spills_light_from_the_clipped_h_into_its_neighbours():
    R, t = _overhead()
    base = render(CAM, R, t, PLAIN, Imaging(), effects=Effects(sensor=Sensor(exposure=3.0)))
    bloom = render(CAM, R, t, PLAIN, Imaging(), effects=Effects(
        sensor=Sensor(exposure=3.0, bloom=0.2, bloom_sigma_px=4.0)))
    ring = _h_mask(R, t, erode_px=-4) & ~_h_mask(R, t, erode_px=-1)
    far = _h_mask(R, t, erode_px=-40) & ~_h_mask(R, t, erode_px=-30)
    gain = _linear(bloom.image[ring]).mean() - _linear(base.image[ring]).mean()
    # Charge above full scale: (0.87 x 3 - 1) = 1.6; a Gaussian of 4 px spills ~ 10-30 %
    # of it 1-4 px out, times the 20 % that spills.
    assert 0.02 < gain < 0.15, gain
    assert abs(_linear(bloom.image[far]).mean() - _linear(base.image[far]).mean()) < 0.003


def test_building_shadow_darkening_and_penumbra_measured_on_the_render():
    """Check the shadow's depth and the 10-90 % width of its edge on the ground."""
    R, t = _overhead(8.0)
    shadow = BuildingShadow(angle=0.0, offset=0.0, penumbra=0.2, darkening=0.6)
    r = render(CAM, R, t, PLAIN, Imaging(), effects=Effects(building_shadow=shadow))
    plain = render(CAM, R, t, PLAIN, Imaging())
    # Along the left leg's centre line (x = -0.7 m): the edge is y = 0, the shadow y > 0.
    ys = np.linspace(-1.2, 1.2, 481)
    pts = np.column_stack([np.full_like(ys, -0.7), ys, np.zeros_like(ys)]) @ R.T + t
    uv = CAM.project(pts)
    ratio = np.array([_linear(r.image[int(round(v)), int(round(u))])
                      / _linear(plain.image[int(round(v)), int(round(u))]) for u, v in uv])
    assert np.median(ratio[ys > 0.3]) == pytest.approx(0.4, abs=0.01)
    assert np.median(ratio[ys < -0.3]) == pytest.approx(1.0, abs=0.005)
    dark = (1 - ratio) / 0.6            # the hidden share of the sun
    y10, y90 = np.interp(0.1, dark, ys), np.interp(0.9, dark, ys)
    u = np.linspace(-1, 1, 20001)
    p = penumbra_profile(u)
    expected = (np.interp(0.9, p, u) - np.interp(0.1, p, u)) * 0.1
    assert y90 - y10 == pytest.approx(expected, rel=0.12)
    assert r.measured['h_building_shadow'] == pytest.approx(0.5, abs=0.03)


def test_penumbra_profile_is_the_hidden_share_of_a_disk():
    assert penumbra_profile(np.array([-2.0, -1.0, 0.0, 1.0, 3.0])) == pytest.approx(
        [0, 0, 0.5, 1, 1])
    # Numerically: the unit disk's area beyond the chord x = -0.4, over pi.
    x = np.linspace(-1, 1, 4001)
    chord = 2 * np.sqrt(1 - x ** 2)
    hidden = np.trapezoid(np.where(x < 0.4, chord, 0), x) / np.pi
    assert penumbra_profile(np.array([0.4]))[0] == pytest.approx(hidden, abs=1e-3)


def test_the_legs_cover_the_share_of_the_h_asked_for():
    R, t = look_at_pose(10.0, 20.0, 30.0, 0.0, (0.12, 0.1))
    plain = render(CAM, R, t, PLAIN, Imaging())
    for share, style in ((0.02, 'dark'), (0.08, 'metallic')):
        legs = Legs(corners=(2, 3), angles=(0.05, -0.1), width_px=50.0, h_fraction=share,
                    defocus_px=5.0, style=style, radiance=0.0 if style == 'dark' else 0.2)
        r = render(CAM, R, t, PLAIN, Imaging(), effects=Effects(legs=legs))
        assert r.measured['legs_h'] == pytest.approx(share, abs=0.004)
        if style == 'dark':
            # Black legs: the H's remaining light is its uncovered share.
            h = _h_mask(R, t)
            covered = 1 - _linear(r.image[h]).sum() / _linear(plain.image[h]).sum()
            assert covered == pytest.approx(share, abs=0.005)
            assert r.image[-1, -1] < 3 and r.image[-1, 0] < 3      # from the corners
    assert r.image[-1, -1] > 5    # metallic legs are lit


def test_legs_edges_are_defocused_by_the_disk():
    R, t = _overhead(12.0)
    legs = Legs(corners=(0,), angles=(0.0,), width_px=60.0, h_fraction=0.05,
                defocus_px=6.0, radiance=0.0)
    r = render(CAM, R, t, Scene(texture='flat', show_h=False, circle=False, perimeter=False),
               Imaging(), effects=Effects(legs=legs))
    # Across the leg, 125 px from the corner along its axis (to the image centre).
    axis = np.array([319.5, 239.5]) / np.hypot(319.5, 239.5)
    normal = np.array([-axis[1], axis[0]])
    s = np.linspace(-60, 60, 241)
    pts = 125.0 * axis + s[:, None] * normal
    vals = np.array([_linear(r.image[int(round(y)), int(round(x))]) for x, y in pts])
    alpha = 1 - vals / np.median(vals[np.abs(s) > 50])
    assert alpha.max() > 0.98
    side, a = s[s > 0], alpha[s > 0]
    width = np.interp(0.1, a[::-1], side[::-1]) - np.interp(0.9, a[::-1], side[::-1])
    # A disk of radius 6 px blurs a straight edge over ~ 2 x 6 x 0.8 px (10-90 %).
    assert 6.0 < width < 12.0, width


def test_motion_blur_psf_is_a_centred_box_of_its_length():
    for length, angle in ((4.0, 0.3), (12.0, 2.0)):
        k = line_psf(length, angle).astype(float)
        assert k.sum() == pytest.approx(1.0)
        n = k.shape[0]
        yy, xx = np.mgrid[0:n, 0:n] - n // 2
        d = np.array([math.cos(angle), math.sin(angle)])
        along, across = xx * d[0] + yy * d[1], -xx * d[1] + yy * d[0]
        assert (k * xx).sum() == pytest.approx(0, abs=1e-6)
        assert (k * yy).sum() == pytest.approx(0, abs=1e-6)
        # A box of length L: variance L^2 / 12, plus the bilinear splat's (about 1/6).
        assert (k * along ** 2).sum() == pytest.approx(length ** 2 / 12 + 1 / 6, abs=0.05)
        assert (k * across ** 2).sum() < 0.2


def test_motion_blur_keeps_the_h_where_it_is():
    R, t = _overhead(12.0, 25.0)
    fx = Effects(motion=MotionBlur(10.0, 0.7))
    plain, blurred = (render(CAM, R, t, PLAIN, Imaging(), effects=e) for e in (None, fx))
    h = _h_mask(R, t, erode_px=-12)
    vv, uu = np.nonzero(h)
    w0, w1 = (_linear(i.image[h]) for i in (plain, blurred))
    for w in (w0, w1):
        assert w.sum() > 0
    assert np.average(uu, weights=w1) == pytest.approx(np.average(uu, weights=w0), abs=0.1)
    assert np.average(vv, weights=w1) == pytest.approx(np.average(vv, weights=w0), abs=0.1)


def test_rolling_shutter_shifts_each_row_as_prescribed():
    R, t = look_at_pose(10.0, 20.0, 10.0)
    rs = RollingShutter(amplitude_px=2.5, period_rows=300.0, phase=0.4)
    scene = Scene(texture='asphalt')
    plain, wobbly = (render(CAM, R, t, scene, Imaging(), effects=e)
                     for e in (None, Effects(rolling_shutter=rs)))
    expected, _ = row_shifts(rs, CAM.height)
    measured = []
    for v in range(20, CAM.height - 20, 23):
        a = plain.image[v, 40:-40].astype(float)
        b = wobbly.image[v, 40:-40].astype(float)
        a, b = a - a.mean(), b - b.mean()
        lags = np.arange(-6, 7)
        c = np.array([(a[6:-6] * np.roll(b, -k)[6:-6]).sum() for k in lags])
        i = int(np.argmax(c))
        sub = 0.5 * (c[i - 1] - c[i + 1]) / (c[i - 1] - 2 * c[i] + c[i + 1])
        measured.append((lags[i] + sub, expected[v]))
    m = np.array(measured)
    assert np.abs(m[:, 0] - m[:, 1]).max() < 0.3, m
    assert np.ptp(m[:, 1]) > 4.0      # the rows really moved both ways


def test_low_light_noise_is_shot_plus_read_noise():
    R, t = _overhead(10.0)
    sensor = Sensor(exposure=0.2, full_well_e=2000.0, read_noise_e=5.0)
    r = render(CAM, R, t, PLAIN, Imaging(), seed=1, effects=Effects(sensor=sensor))
    for mask, grey in ((_h_mask(R, t, erode_px=3), 240.0),
                       (_h_mask(R, t, erode_px=-30) & ~_h_mask(R, t, erode_px=-8), 60.0)):
        mean_lin = float(srgb_decode(np.float32(grey / 255.0))) * 0.2
        electrons = mean_lin * 2000.0
        sigma_lin = math.sqrt(electrons + 25.0) / 2000.0
        slope = float(srgb_encode(np.float32(mean_lin + 1e-4))
                      - srgb_encode(np.float32(mean_lin - 1e-4))) / 2e-4
        values = r.image[mask].astype(float)
        assert values.mean() == pytest.approx(255 * srgb_encode(np.float32(mean_lin)), abs=1.0)
        assert values.std() == pytest.approx(255 * slope * sigma_lin, rel=0.12)


def test_worn_paint_has_bare_spots_inside_and_an_intact_outline():
    R, t = _overhead(7.0)
    worn = WornPaint(mottle=0.15, mottle_scale=0.2, bare=0.2, spot_scale=0.15,
                     edge_margin=0.06, edge_chips=0.0)
    r = render(CAM, R, t, PLAIN, Imaging(), seed=5, effects=Effects(worn=worn))
    assert r.measured['h_bare'] == pytest.approx(0.2, abs=0.04)
    h = _h_mask(R, t, erode_px=2)
    dark = (r.image[h] < 150).mean()
    assert 0.12 < dark < 0.28, dark
    # The band just inside the outline (2 px at 79 px/m, within the 6 cm margin) is paint.
    band = _h_mask(R, t, erode_px=1) & ~_h_mask(R, t, erode_px=3)
    assert (r.image[band] > 150).mean() > 0.97
    paint = r.image[h][r.image[h] > 150].astype(float)
    assert 5 < paint.std() < 40      # mottled


def test_vehicle_shadow_covers_its_share_and_is_soft():
    shadow = VehicleShadow(centre=(-0.7, 0.5), heading=0.3, span=1.2, darkening=0.6)
    share = vehicle_shadow_coverage(MARKER, shadow)
    assert 0.03 < share < 0.2
    bigger = vehicle_shadow_coverage(MARKER, VehicleShadow((-0.7, 0.5), 0.3, 1.5))
    assert bigger > share
    R, t = _overhead(10.0)
    r = render(CAM, R, t, PLAIN, Imaging(), effects=Effects(vehicle_shadow=shadow))
    assert r.measured['h_vehicle_shadow'] == pytest.approx(share, abs=0.015)
    plain = render(CAM, R, t, PLAIN, Imaging())
    h = _h_mask(R, t, erode_px=1)
    ratio = _linear(r.image[h]) / _linear(plain.image[h])
    assert ratio.min() == pytest.approx(0.4, abs=0.03)      # under the body: the umbra
    # Penumbra 10 m x 0.0093 = 9 cm: soft, some pixels half way.
    assert ((ratio > 0.5) & (ratio < 0.9)).sum() > 20


def test_the_glint_is_where_the_sun_mirrors_whatever_the_view():
    glint = WetGlint(point=(0.7, -0.9), lobe_deg=1.0, peak=5.0, darkening=0.5)
    for R, t in (_overhead(10.0), look_at_pose(14.0, 35.0, 60.0, 0.0, (0.1, -0.05))):
        r = render(CAM, R, t, Scene(), Imaging(blur_sigma=1.0),
                   effects=Effects(wet=glint))
        centre = CAM.project((np.array([0.7, -0.9, 0.0]) @ R.T + t)[None])[0]
        sat = np.argwhere(r.image == 255)
        assert len(sat) > 10
        assert np.linalg.norm(sat.mean(axis=0)[::-1] - centre) < 1.5
        assert 0 < r.measured['h_glint'] < 0.5


def test_the_wet_pad_is_darker_and_its_paint_less_so():
    R, t = _overhead(10.0)
    wet = WetGlint(point=(50.0, 50.0), lobe_deg=0.5, peak=1.0, darkening=0.5,
                   paint_darkening=0.9)     # the glint far off the image
    r = render(CAM, R, t, PLAIN, Imaging(), effects=Effects(wet=wet))
    plain = render(CAM, R, t, PLAIN, Imaging())
    h, pad = _h_mask(R, t, erode_px=2), _h_mask(R, t, erode_px=-30) & ~_h_mask(R, t, -6)
    assert np.median(_linear(r.image[h]) / _linear(plain.image[h])) == pytest.approx(0.9, 0.01)
    assert np.median(_linear(r.image[pad]) / _linear(plain.image[pad])) == pytest.approx(
        0.5, abs=0.02)


def test_decoy_markings_have_the_h_strokes():
    x, t = x_polygon(MARKER), t_polygon(MARKER)
    a = 0.5 * math.hypot(3.0, 1.8) - 0.2
    crossing = math.asin(2 * 3.0 * 1.8 / (3.0 ** 2 + 1.8 ** 2))     # angle between the bars
    overlap = 0.4 * 0.4 / math.sin(crossing)
    assert cv2.contourArea(x.astype(np.float32)) == pytest.approx(2 * 2 * a * 0.4 - overlap,
                                                                  rel=1e-6)
    assert cv2.contourArea(t.astype(np.float32)) == pytest.approx(
        1.8 * 0.4 + 0.4 * (3.0 - 0.4), rel=1e-6)
    with pytest.raises(ValueError):
        Scene(decoy='O')


def test_conditions_spread_over_their_stated_ranges():
    """Each condition's strength on a few frames, measured on the renders."""
    ranges = {'legs': ('legs_h', 0.009, 0.105), 'vehicle_shadow': ('h_vehicle_shadow', 0.04, 0.16),
              'overexposed': ('h_clipped', 0.5, 1.0), 'worn': ('h_bare', 0.03, 0.3)}
    for name, (key, lo, hi) in ranges.items():
        for k in (0, 1):
            r = condition_frame(name, k)
            assert lo <= r.measured[key] <= hi, (name, k, r.measured)
    for k in range(8):
        f = frame(k)
        assert in_view(f.camera, MARKER, f.rotation, f.translation)
        assert 3.0 <= np.linalg.norm(f.translation) <= 30.0
    neg = condition_frame('glint', 1, negative=True)
    assert not frame(1, negative=True).scene.show_h and neg.measured
    with pytest.raises(ValueError, match='unknown condition'):
        condition_frame('fog', 0)


@pytest.mark.parametrize('bad', [
    lambda: Sensor(exposure=0.0), lambda: Sensor(read_noise_e=3.0),
    lambda: Legs(corners=(5,), angles=(0.0,)), lambda: Legs(corners=(0, 1), angles=(0.0,)),
    lambda: Legs(style='chrome'), lambda: WornPaint(bare=1.5),
    lambda: BuildingShadow(darkening=1.2), lambda: VehicleShadow(arms=3),
    lambda: WetGlint(lobe_deg=0.0), lambda: MotionBlur(length_px=-1.0),
    lambda: RollingShutter(period_rows=1.0), lambda: WeatheredPatches(level=300.0)])
def test_bad_effect_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        bad()


def test_a_tag_is_painted_cell_by_cell_on_its_sheet():
    cells = ((1, 1, 1, 1, 1), (1, 0, 1, 0, 1), (1, 0, 0, 1, 1), (1, 1, 0, 0, 1), (1, 1, 1, 1, 1))
    R, t = _overhead(8.0)
    scene = Scene(texture='flat', show_h=False, circle=False, perimeter=False, pad=False,
                  tag=cells, tag_side=2.0)
    img = render(CAM, R, t, scene, Imaging()).image
    c = 2.0 / 5
    for i, row in enumerate(cells):
        for j, ink in enumerate(row):
            centre = np.array([-1.0 + (j + 0.5) * c, 1.0 - (i + 0.5) * c, 0.0])
            u, v = np.round(CAM.project((centre @ R.T + t)[None])[0]).astype(int)
            assert (img[v, u] < 60) == bool(ink), (i, j, img[v, u])
    # The quiet zone (2 cells of paper) and the ground beyond it.
    for x, expect_paper in ((1.0 + 0.5 * c, True), (1.0 + 1.5 * c, True), (1.0 + 2.5 * c, False)):
        u, v = np.round(CAM.project((np.array([x, 0.0, 0.0]) @ R.T + t)[None])[0]).astype(int)
        assert (img[v, u] > 200) == expect_paper
    with pytest.raises(ValueError):
        render(CAM, R, t, Scene(tag=((1, 1), (1, 1))), Imaging())
