"""The Fig. 3 gain map: closed-loop stability of the upright over a ``k x K_P`` grid from the
generated linearisation (the Jacobian of ``closed_loop_ida_pbc`` at the origin, eq. (23)),
next to the exact boundary ``stability_boundary`` of the derivation."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sipctl import limits
from sipctl.errors import ParameterError
from sipctl.model import stability as analysis
from sipctl.params import MAX_GAIN, MAX_PARAMETER, PhysicalParams
from sipctl.sweeps.common import Progress

GAIN_MAP_BYTES_PER_POINT = 1000  # the 4 x 4 Jacobian, its eigenvalues and the grid, with copies


@dataclass
class GainMap:
    """Stability of ``q = q_d = 0`` over ``k x K_P`` (Fig. 3), two ways."""

    k: np.ndarray  # (Nk,)
    K_P: np.ndarray  # (Np,)
    max_real_eig: np.ndarray  # (Nk, Np): largest real part of eq. (23)'s eigenvalues
    stable_linearisation: np.ndarray  # max_real_eig < 0
    stable_boundary: np.ndarray  # k > k_min and K_P > kp_min (stability_boundary)
    kp_min: np.ndarray  # (Nk,) the exact boundary; nan where k <= k_min (no K_P works)
    k_min: float
    meta: dict

    def disagreements(self, margin: float = 1e-6) -> np.ndarray:
        """Grid points where the two disagree and that are not within ``margin`` (relative)
        of the exact boundary: this must be empty."""
        near = np.abs(self.K_P[None, :] - self.kp_min[:, None]) <= margin * np.maximum(
            1.0, np.abs(self.kp_min[:, None]))
        near |= (np.abs(self.k - self.k_min) <= margin * max(1.0, abs(self.k_min)))[:, None]
        return np.argwhere((self.stable_linearisation != self.stable_boundary) & ~near)

    def arrays(self) -> dict[str, np.ndarray]:
        """The map's arrays, as ``sipctl sweep gains --out`` saves them (:func:`sipctl.sweeps.store.save`)."""
        return {"k": self.k, "K_P": self.K_P, "max_real_eig": self.max_real_eig,
                "stable_linearisation": self.stable_linearisation, "stable_boundary": self.stable_boundary,
                "kp_min": self.kp_min, "k_min": np.array(self.k_min)}

    def plot(self):
        """The figure of ``sipctl sweep gains --plot`` (:func:`sipctl.plots.gain_map_figure`)."""
        from sipctl import plots

        return plots.gain_map_figure(self)

    def to_dict(self) -> dict:
        return {**self.meta, "points": int(self.stable_boundary.size),
                "stable_points": int(self.stable_linearisation.sum()),
                "disagreements_off_boundary": int(len(self.disagreements())), "k_min": self.k_min}


def gains(k_values: Sequence[float], kp_values: Sequence[float], K_B: float | None = None,
          K_V: float | None = None, params: PhysicalParams | None = None,
          progress: Progress | None = None) -> GainMap:
    """Fig. 3: closed-loop stability of the upright equilibrium over a ``k x K_P`` grid.

    For each point, the eigenvalues of the generated Jacobian of ``closed_loop_ida_pbc`` at
    ``x = 0, q_d = 0`` (eq. (23)) and, next to them, the exact condition
    ``k > k_min and K_P > kp_min`` of the derivation (``stability_boundary``), both from
    :func:`sipctl.model.stability.stability_map`. ``params`` supplies ``m, l, D, g, beta`` (its ``k``
    is replaced by the grid's); ``K_B``, ``K_V`` default to Table I's ``k = 1`` row (the catalogue).
    """
    params = params or PhysicalParams()
    k_values = np.asarray(k_values, dtype=float)
    kp_values = np.asarray(kp_values, dtype=float)
    nk, npp = len(k_values), len(kp_values)
    if nk == 0 or npp == 0:
        raise ParameterError("k_values and kp_values must not be empty")
    for name, values, bound in (("k", k_values, MAX_PARAMETER), ("K_P", kp_values, MAX_GAIN)):
        if not np.all(np.isfinite(values) & (np.abs(values) <= bound)):
            raise ParameterError(f"the {name} values must be finite and at most {bound:g} in magnitude")
    limits.check_points(float(nk) * npp, GAIN_MAP_BYTES_PER_POINT, "a gain map")
    K_B, K_V = analysis.ida_pbc_gain(K_B, "K_B"), analysis.ida_pbc_gain(K_V, "K_V")
    smap = analysis.stability_map(params, K_B, k_values, kp_values, K_V, k_curve=k_values)
    max_re = smap.max_real_eig.reshape(npp, nk).T  # meshgrid order is K_P-major
    kp_min = smap.kp_curve  # NaN where k <= k_min: no K_P stabilises
    bound = np.nan_to_num(kp_min, nan=np.inf)[:, None]
    stable_b = np.isfinite(kp_min)[:, None] & (kp_values[None, :] > bound)
    if progress:
        progress(nk * npp, nk * npp)
    meta = {"sweep": "gains", "K_B": K_B, "K_V": K_V, "params": params.to_dict(),
            "k_range": [float(k_values.min()), float(k_values.max())],
            "kp_range": [float(kp_values.min()), float(kp_values.max())], "grid": [nk, npp]}
    return GainMap(k=k_values, K_P=kp_values, max_real_eig=max_re, stable_linearisation=max_re < 0,
                   stable_boundary=stable_b, kp_min=kp_min, k_min=smap.k_min, meta=meta)
