"""Statistical day profile of the wholesale price, fitted to AEMO data (the embedded default).

Fitted by ``python -m evsafe.data.fit aemo`` into ``evsafe/data/params/aemo_prices.json``:
for each hour of day (interval start, NEM time) the empirical quantiles of the hourly
mean regional reference price (AUD/MWh) at :data:`QUANTILE_LEVELS`, and the lag-1 (one
hour) autocorrelation ``rho`` of the normal scores of those prices.

Sampling one day (a Gaussian copula): ``z_0 ~ N(0, 1)``, ``z_h = rho z_{h-1} +
sqrt(1 - rho^2) e_h``; the price of hour ``h`` is the fitted quantile function of hour
``h`` (piecewise linear between the stored quantiles) at ``Phi(z_h)``. Each hour's
marginal distribution therefore follows the data, negative prices included, and
consecutive hours are correlated like the data's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np
from scipy.special import ndtr

#: Quantile levels stored per hour of day.
QUANTILE_LEVELS: tuple[float, ...] = (0.0, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95, 1.0)


@dataclass(frozen=True)
class WholesalePriceModel:
    """Hour-of-day quantile model of the wholesale price.

    Attributes:
        quantile_levels: probabilities, shape ``(L,)``, increasing from 0 to 1.
        hourly_quantiles_aud_per_mwh: shape ``(24, L)``, AUD/MWh, non-decreasing along axis 1.
        rho: lag-1 hour autocorrelation of the normal scores, in (-1, 1).
        meta: provenance as stored in the JSON file.
    """

    quantile_levels: np.ndarray
    hourly_quantiles_aud_per_mwh: np.ndarray
    rho: float
    meta: dict

    @classmethod
    def from_json(cls, path: str | Path) -> WholesalePriceModel:
        """Read a file written by ``python -m evsafe.data.fit aemo``; ``ValueError`` naming the
        file and field when malformed."""
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"{path}: cannot read price-model JSON ({err})") from err
        if not isinstance(doc, dict):
            raise ValueError(f"{path}: expected a JSON object")
        for key in ("quantile_levels", "hourly_quantiles_aud_per_mwh", "rho"):
            if key not in doc:
                raise ValueError(f"{path}: missing field {key}")
        levels = np.asarray(doc["quantile_levels"], dtype=float)
        q = np.asarray(doc["hourly_quantiles_aud_per_mwh"], dtype=float)
        if levels.ndim != 1 or levels[0] != 0 or levels[-1] != 1 or np.any(np.diff(levels) <= 0):
            raise ValueError(f"{path}: quantile_levels must increase from 0 to 1")
        if q.shape != (24, levels.size) or not np.all(np.isfinite(q)) or np.any(np.diff(q, axis=1) < 0):
            raise ValueError(f"{path}: hourly_quantiles_aud_per_mwh must be finite, shape (24, {levels.size}), "
                             f"non-decreasing per hour")
        rho = float(doc["rho"])
        if not -1 < rho < 1:
            raise ValueError(f"{path}: rho must lie in (-1, 1), got {rho}")
        meta = {k: v for k, v in doc.items() if k not in ("quantile_levels", "hourly_quantiles_aud_per_mwh")}
        return cls(levels, q, rho, meta)

    @classmethod
    def default(cls) -> WholesalePriceModel:
        """The committed fit (``evsafe/data/params/aemo_prices.json``)."""
        return _default_price_model()

    def sample_day(self, rng: np.random.Generator) -> np.ndarray:
        """Hourly mean prices of one day, shape ``(24,)``, AUD/MWh (hour 0 = 00:00-01:00)."""
        e = rng.standard_normal(24)
        z = np.empty(24)
        z[0] = e[0]
        s = np.sqrt(1 - self.rho**2)
        for h in range(1, 24):
            z[h] = self.rho * z[h - 1] + s * e[h]
        u = ndtr(z)
        return np.array([np.interp(u[h], self.quantile_levels, self.hourly_quantiles_aud_per_mwh[h]) for h in range(24)])


@lru_cache(maxsize=1)
def _default_price_model() -> WholesalePriceModel:
    ref = resources.files("evsafe.data") / "params" / "aemo_prices.json"
    with resources.as_file(ref) as path:
        return WholesalePriceModel.from_json(path)
