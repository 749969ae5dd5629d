"""QFT templates: the image of the plant family at each design frequency, with a convergence check.

The template at omega is the set {P(j omega; p)} over the sampled parameter box, kept as complex
responses and as Nichols coordinates (phase in deg, magnitude in dB). Phases are continuous:
``phase_deg = nominal phase (continuous in omega) + angle(P / P0)``.

Convergence: a template sampled with ``n_edge`` points per box edge is compared with one of
``2 n_edge``; the change is the largest movement of the support function of the template hull in
the Nichols plane (deg and dB taken as equal units) over 90 directions. Refinement doubles
``n_edge`` until the change is below ``tol_db`` or ``max_refine`` doublings were done; the
*coarser* template of the last pair is returned (it is within the reported change of the finer).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import pandas as pd

from workbench.design.errors import SpecError
from workbench.design.family import PlantFamily, is_parametric

log = logging.getLogger(__name__)

_N_DIRECTIONS = 90


@dataclass(frozen=True)
class Templates:
    """Templates of a family at the design frequencies (see the module docstring).

    ``response``: (n_omega, n_points) complex, N per duty; ``params``: parameter arrays of
    the points; ``nominal_*``: the nominal plant; ``hull_change_db``: achieved change per
    frequency at the last refinement; ``converged``: all changes below ``tol_db``.
    """

    family_name: str
    omegas_rad_s: np.ndarray
    params: dict[str, np.ndarray]
    response: np.ndarray
    nominal_params: dict[str, float]
    nominal_response: np.ndarray
    nominal_phase_deg: np.ndarray
    n_edge: int
    n_interior: int
    hull_change_db: np.ndarray
    tol_db: float
    converged: bool

    @property
    def n_points(self) -> int:
        return self.response.shape[1]

    def ratio(self) -> np.ndarray:
        """P / P0 at each frequency, (n_omega, n_points)."""
        return self.response / self.nominal_response[:, None]

    def phase_deg(self) -> np.ndarray:
        return self.nominal_phase_deg[:, None] + np.degrees(np.angle(self.ratio()))

    def mag_db(self) -> np.ndarray:
        return 20 * np.log10(np.abs(self.response))

    def to_frame(self) -> pd.DataFrame:
        """Tidy table, one row per (frequency, point): omega_rad_s, phase_deg, mag_db, params."""
        n_w, n = self.response.shape
        cols = {"omega_rad_s": np.repeat(self.omegas_rad_s, n),
                "phase_deg": self.phase_deg().ravel(),
                "mag_db": self.mag_db().ravel()}
        for k, v in self.params.items():
            cols[k] = np.tile(v, n_w)
        return pd.DataFrame(cols)


def _nichols(resp: np.ndarray, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = resp / p0[:, None]
    return np.degrees(np.angle(q)), 20 * np.log10(np.abs(resp))


def _support(ph: np.ndarray, mag: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Support function of the point set per frequency: (n_omega, n_dirs)."""
    return np.max(ph[:, :, None] * dirs[None, None, :, 0] + mag[:, :, None] * dirs[None, None, :, 1],
                  axis=1)


def templates(family: PlantFamily, omegas_rad_s: np.ndarray | list[float] | tuple[float, ...], *, n_edge: int = 420, n_interior: int = 200, tol_db: float = 0.05,
              max_refine: int = 2, rng: np.random.Generator | None = None) -> Templates:
    """Templates of ``family`` at ``omegas_rad_s`` (rad/s) with a convergence check.

    ``n_edge`` points per box edge and ``n_interior`` random interior points (``rng``, default
    ``default_rng(0)``: deterministic). Raises :class:`workbench.design.DesignError` for an
    improper or unstable family (see ``ParametricFamily.validate``).

    >>> from workbench.design.paper import paper_family
    >>> t = templates(paper_family(), [1.0], n_edge=50, n_interior=10)
    """
    w = np.atleast_1d(np.asarray(omegas_rad_s, dtype=float))
    if w.ndim != 1 or len(w) == 0 or np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise SpecError("omegas_rad_s", omegas_rad_s, "frequencies > 0 rad/s")
    if not (isinstance(tol_db, int | float) and tol_db > 0):
        raise SpecError("tol_db", tol_db, "a tolerance > 0 dB")
    p0 = family.nominal_response(w)
    phase0 = np.degrees(family.nominal_phase_rad(w))
    ang = np.linspace(0, 2 * np.pi, _N_DIRECTIONS, endpoint=False)
    dirs = np.stack([np.cos(ang), np.sin(ang)], axis=1)

    def sample(n_e: int):
        pts = family.samples(n_edge=n_e, n_interior=n_interior,
                             rng=np.random.default_rng(0) if rng is None else rng)
        family.validate(pts)
        return pts, family.response(w, pts)

    pts, resp = sample(n_edge)
    change = np.zeros(len(w))
    n_e = n_edge
    if is_parametric(family):  # a measured family has nothing to refine
        for _ in range(max_refine):
            pts_f, resp_f = sample(2 * n_e)
            s_c = _support(*_nichols(resp, p0), dirs)
            s_f = _support(*_nichols(resp_f, p0), dirs)
            change = np.max(np.abs(s_f - s_c), axis=1)
            log.debug("templates n_edge %d -> %d: hull change %.4g dB", n_e, 2 * n_e, change.max())
            if change.max() < tol_db:
                break
            pts, resp, n_e = pts_f, resp_f, 2 * n_e
    converged = bool(change.max() < tol_db)
    for a in (w, p0, phase0, resp, change):
        a.setflags(write=False)
    return Templates(family_name=getattr(family, "name", "family"), omegas_rad_s=w, params=pts,
                     response=resp, nominal_params=family.nominal_params, nominal_response=p0,
                     nominal_phase_deg=phase0, n_edge=n_e, n_interior=n_interior, hull_change_db=change,
                     tol_db=float(tol_db), converged=converged)
