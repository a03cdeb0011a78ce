# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric fit's parameters, its model's prediction and Jacobian, and its solver.

Parameters, in order: the pose step ``[δt, ω]`` (``t <- t + δt``, ``R <- exp(ω) R``), the
blur (σ, or the covariance's three entries), the dilation, then [gain, offset, ring gain,
lighting ramp], those configured. The solver is Levenberg-Marquardt with IRLS weights
(:mod:`.uncertainty`'s losses) and Gaussian priors on the dilation and the ring's gain.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math

import numpy as np

from .model import eigenvalues_2x2, Evaluation, HModel
from .pixels import Band
from .results import PhotometricConfig
from .start import grid_jacobian
from .surround import ring_profile
from .uncertainty import add_priors, loss_cost, loss_weights, prior_cost, residuals, \
    robust_scale
from ..errors import DegenerateGeometryError
from ..frames import exp_so3
from ..marker import HMarker
from ..small_solvers import solve
from ..tone import grey_per_light


#: The smallest total blur σ the fit accepts (a sharp image still integrates over the pixel).
MIN_TOTAL_SIGMA = 0.2

#: A step with the damping at most this is nearly Gauss-Newton's: small, it is the last.
_NEAR_GAUSS_NEWTON = 1e-2

#: The ring gain's weak prior σ (grey levels): no pull where the band sees the ring.
_RING_PRIOR = 1000.0


@dataclass
class State:
    """What the fit varies.

    The pose, the total blur covariance (px²), the dilation (px) and [gain, offset, ring
    gain, lighting ramp], those configured.
    """

    R: np.ndarray
    t: np.ndarray
    blur: np.ndarray
    dilation: float
    photo: np.ndarray


class Solver:
    """The fit's model and solver for one marker and configuration."""

    def __init__(self, model: HModel, marker: HMarker, config: PhotometricConfig,
                 focal: tuple[float, float]) -> None:
        self.model, self.marker, self.config, self.focal = model, marker, config, focal
        self.n_blur = 1 if config.blur == 'isotropic' else 3
        self.n_dil = 1 if config.dilation else 0
        self.n_ring = 0 if config.ring_m is None else 1
        self.n_light = 2 if config.lighting == 'gradient' else 0

    def start(self, R: np.ndarray, t: np.ndarray, sigma_px: float) -> State:
        """Return a state at a pose with an isotropic blur σ (pixels), no photometry yet."""
        return State(R, t, sigma_px * sigma_px * np.eye(2), 0.0,
                     np.zeros(2 + self.n_ring + self.n_light))

    def with_ring(self, band: Band, st: State) -> Band:
        """Return the band with the ring's profile for state ``st``, where a ring is modelled.

        Phase 2 keeps it where it starts, the pose and the blur moving by a fraction of a
        pixel: the ring's edge explains the pixels it reaches with a gain of its own, and
        that much on where it lies changes nothing the pose notices. (Phase 1, whose pose
        and blur move pixels, leaves it to :meth:`evaluate`: a ring drawn at the start's
        blur makes a small H grow again.)
        """
        if not self.n_ring:
            return band
        return replace(band, ring=ring_profile(st.R, st.t, st.blur, band.pixels,
                                               self.config.ring_m))

    def evaluate(self, st: State, band: Band, model: HModel | None = None) -> Evaluation:
        """Evaluate the H model (or ``model``) with its derivatives (and the band's ring)."""
        ev = (model or self.model).evaluate(st.R, st.t, st.blur, band.pixels, True,
                                            st.dilation)
        if self.n_ring:
            ring = band.ring if band.ring is not None else self.with_ring(band, st).ring
            ev = replace(ev, ring=ring)
        return ev

    def predict(self, st: State, band: Band, ev: Evaluation) -> tuple[np.ndarray, np.ndarray]:
        """Return (predicted grey levels (N,), Jacobian (N, P)) from an evaluation at ``st``."""
        px = band.pixels
        gain, offset = st.photo[0], st.photo[1]
        base = offset + gain * ev.h
        if self.n_ring:
            base = base + st.photo[2] * ev.ring
        kl = 2 + self.n_ring                       # where the lighting ramp's parameters start
        if self.n_light:
            d = (px.uv - band.centre) / band.extent
            light = 1.0 + d @ st.photo[kl:kl + 2]
        else:
            light = None
        nb, k = self.n_blur, 6 + self.n_blur + self.n_dil
        J = np.empty((len(px), k + kl + self.n_light))
        gl = gain if light is None else gain * light
        if light is None:
            np.multiply(ev.d_pose, gain, out=J[:, :6])
        else:
            np.multiply(ev.d_pose, gl[:, None], out=J[:, :6])
        if nb == 1:       # Σ = s² I: dΣ/ds = 2 s I
            J[:, 6] = gl * (ev.d_blur[:, 0] + ev.d_blur[:, 2]) * (2.0 * math.sqrt(st.blur[0, 0]))
        else:
            np.multiply(ev.d_blur, gl if light is None else gl[:, None], out=J[:, 6:9])
        if self.n_dil:
            J[:, 6 + nb] = gl * ev.d_dilation
        # The ring moves with the pose, but only its gain is fitted: its pixels explain the
        # ring, the H's edges the pose.
        J[:, k] = ev.h if light is None else ev.h * light
        J[:, k + 1] = 1.0 if light is None else light
        if self.n_ring:
            J[:, k + 2] = ev.ring if light is None else ev.ring * light
        if self.n_light:
            J[:, k + kl:] = base[:, None] * d
            base = base * light
        grey = grey_per_light(base, px.tone)
        if grey is not None:
            J *= grey[:, None]
        return base, J

    def gain_map(self, st: State, band: Band) -> np.ndarray:
        """(N,) the H's contrast at each pixel: the gain, times the lighting ramp if fitted."""
        gain = np.full(len(band.pixels), float(st.photo[0]))
        if self.n_light:
            kl = 2 + self.n_ring
            gain *= 1.0 + (band.pixels.uv - band.centre) / band.extent @ st.photo[kl:kl + 2]
        return gain

    def step(self, st: State, delta: np.ndarray) -> State | None:
        """Return the state moved by ``delta`` (None when the blur would leave its domain)."""
        nb = self.n_blur
        if nb == 1:
            s = max(math.sqrt(st.blur[0, 0]) + float(delta[6]), MIN_TOTAL_SIGMA)
            blur = s * s * np.eye(2)
        else:
            blur = st.blur + np.array([[delta[6], delta[7]], [delta[7], delta[8]]])
            if eigenvalues_2x2(blur)[0] < MIN_TOTAL_SIGMA ** 2:
                return None
        dilation = st.dilation + (float(delta[6 + nb]) if self.n_dil else 0.0)
        return State(exp_so3(delta[3:6]) @ st.R, st.t + delta[:3], blur, dilation,
                     st.photo + delta[6 + nb + self.n_dil:])

    def solve(self, st: State, band: Band, ev: Evaluation, loss: str, tolerance_px: float,
              max_iterations: int | None = None, pose_only: bool = False
              ) -> tuple[State, Evaluation, int, bool, np.ndarray | None]:
        """Levenberg-Marquardt with IRLS weights from state ``st`` (evaluated as ``ev``).

        Returns (state, its evaluation, iterations, converged, the last step): converged once
        the next (nearly Gauss-Newton) step would move the edges by less than
        ``tolerance_px`` (:meth:`step_px`), or when no step that moves them more lowers the
        cost, within
        ``max_iterations`` (default the configuration's). That step is returned, not taken:
        the model is not evaluated after it (the caller may take it, :meth:`step`: from a
        point so near the minimum a Gauss-Newton step lands within a few thousandths of a
        pixel of it, and the cost changes by far less than the noise). ``pose_only``: the
        blur and the dilation stay as they are.
        """
        held = np.arange(6, 6 + self.n_blur + self.n_dil) if pose_only else np.zeros(0, int)
        # The grid's Jacobian at the start serves every step's size: the pose moves little.
        Jg = grid_jacobian(self.marker, self.focal, st.R, st.t)
        f, J = self.predict(st, band, ev)
        r, valid, plain = residuals(band, ev, f)
        lam = 1e-3
        it = 0
        for it in range(1, (max_iterations or self.config.max_iterations) + 1):
            scale = robust_scale(r[plain])
            w = loss_weights(r / scale, loss) * valid
            cost = loss_cost(r / scale, loss, valid) + self.prior_cost(st)
            JtW = J.T * w
            A = JtW @ J
            b = JtW @ r
            self.add_prior(st, scale, A, b)
            A[held, :] = 0.0
            A[:, held] = 0.0
            A[held, held] = 1.0
            b[held] = 0.0
            accepted = None
            for attempt in range(8):
                delta = solve(A + lam * np.diag(np.diag(A)), b)
                if delta is not None and self.step_px(st, delta, Jg) < tolerance_px:
                    if attempt == 0 and lam <= _NEAR_GAUSS_NEWTON:
                        return st, ev, it - 1, True, delta
                    # Damped after a refused step, and still none that moves anything.
                    return st, ev, it - 1, True, None
                trial = None if delta is None else self.step(st, delta)
                if trial is not None:
                    try:
                        ev2 = self.evaluate(trial, band)
                    except DegenerateGeometryError:
                        ev2 = None
                    if ev2 is not None:
                        f2, J2 = self.predict(trial, band, ev2)
                        r2, valid2, plain2 = residuals(band, ev2, f2)
                        if loss_cost(r2 / scale, loss, valid2) \
                                + self.prior_cost(trial) <= cost:
                            accepted = (trial, ev2, J2, (r2, valid2, plain2), delta)
                            break
                lam *= 10.0
            if accepted is None:
                return st, ev, it, True, None   # no step lowers the cost: at the minimum
            st, ev, J, (r, valid, plain), delta = accepted
            lam = max(lam * 0.1, 1e-7)
        return st, ev, it, False, None

    def step_px(self, st: State, delta: np.ndarray, Jg: np.ndarray | None) -> float:
        """How far a step moves the H's edges, pixels.

        The largest of the grid points' RMS motion (``Jg``: their Jacobian, :func:`.start.
        grid_jacobian`), the blur's change of width (σ) and the dilation's. (The photometry
        is linear in the model: a Gauss-Newton step sets it whole.)
        """
        if Jg is None:
            return math.inf
        moved = float(np.sqrt(2.0 * np.mean((Jg @ delta[:6]) ** 2)))
        nb = self.n_blur
        if nb == 1:
            widths = abs(float(delta[6]))
        else:       # Σ's change over 2 σ: the width's change, along the narrower axis at most
            widths = float(np.abs(delta[6:9]).max()) / (
                2.0 * math.sqrt(max(eigenvalues_2x2(st.blur)[0], MIN_TOTAL_SIGMA ** 2)))
        dilation = abs(float(delta[6 + nb])) if self.n_dil else 0.0
        return max(moved, widths, dilation)

    def priors(self, st: State) -> list[tuple[int, float, float]]:
        """(parameter index, value, prior σ) of the parameters with a Gaussian prior at 0.

        The dilation's (see ``dilation_prior_px``), and a weak one on the ring's gain, which
        keeps the normal equations regular when no band pixel sees the ring (a large H).
        """
        out = []
        if self.n_dil:
            out.append((6 + self.n_blur, st.dilation, self.config.dilation_prior_px))
        if self.n_ring:
            out.append((6 + self.n_blur + self.n_dil + 2, float(st.photo[2]), _RING_PRIOR))
        return out

    def prior_cost(self, st: State) -> float:
        return prior_cost(self.priors(st))

    def add_prior(self, st: State, scale: float, A: np.ndarray, b: np.ndarray) -> None:
        add_priors(self.priors(st), scale, A, b)
