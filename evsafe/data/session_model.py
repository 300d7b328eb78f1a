"""Statistical EV-session generator fitted to Caltech ACN-Data (the embedded default).

Model, per day type (weekday Mon-Fri / weekend Sat-Sun), fitted by
``python -m evsafe.data.fit acn`` and stored in ``evsafe/data/params/acn_sessions.json``:

* sessions per day: each day draws one site-wide intensity factor ``g ~ Gamma(k, 1/k)``
  (mean 1; ``k`` fitted from the over-dispersion of the daily session counts, Poisson
  when they are not over-dispersed), then each station draws
  ``Poisson(sessions_per_evse_day * n_chargers * g)`` sessions;
* arrival time: an hour of day from the fitted 24-bin histogram, uniform within the hour
  (local wall-clock hours);
* stay duration and energy demand: given the arrival period (the 6-hour block of
  ``period_edges_h`` the arrival falls in), ``(ln stay_h, ln demand_kwh)`` is bivariate
  normal with the fitted means, standard deviations and correlation. Periods with fewer
  than ``MIN_PERIOD_SESSIONS`` fitting sessions use the day type's pooled values.

Energy demand is ``kwh_requested`` where the driver gave one, else ``kwh_delivered``; the
caps (what the charger can deliver during the stay, the battery window) are applied when
the sessions are put on chargers, not here.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

#: Arrival-period edges, hours after local midnight.
PERIOD_EDGES_H: tuple[float, ...] = (0.0, 6.0, 12.0, 18.0, 24.0)
#: Minimum number of fitting sessions for a period to get its own parameters.
MIN_PERIOD_SESSIONS = 20
#: Time between leaving the workplace charger and plugging in at home, hours (an assumption:
#: about the mean one-way commute by car in US and Australian cities).
RESIDENTIAL_COMMUTE_H = 0.5


class RawSessions(NamedTuple):
    """Sessions drawn for one station-day, before charger assignment (shape ``(n,)`` each)."""

    arrival_h: np.ndarray  #: arrival, hours after local midnight, in [0, 24)
    stay_h: np.ndarray  #: connection duration, hours (> 0; may run past midnight)
    demand_kwh: np.ndarray  #: energy the driver wants, kWh (> 0, uncapped)


def residential_sessions(workplace: RawSessions, commute_h: float = RESIDENTIAL_COMMUTE_H) -> RawSessions:
    """Evening home-charging sessions of the drivers of ``workplace`` sessions.

    Each driver plugs in at home ``commute_h`` hours after leaving the workplace charger
    (``arrival + stay + commute_h``) and stays connected until the end of the day (local
    midnight, the episode's end; the car leaves the next morning, outside the day), asking for
    the energy of its workplace session (the same driver's daily need). Drivers who would get
    home at or after midnight do not plug in on this day and are not returned.

    Args:
        workplace: sessions drawn from the workplace (ACN-fitted) model.
        commute_h: hours from leaving work to plugging in at home (>= 0).

    Returns:
        The evening sessions, in the order of ``workplace`` (arrival in [0, 24) h, stay
        ``24 - arrival`` h, demand unchanged).
    """
    keep = home_before_midnight(workplace, commute_h)
    home = workplace.arrival_h[keep] + workplace.stay_h[keep] + commute_h
    return RawSessions(arrival_h=home, stay_h=24.0 - home, demand_kwh=workplace.demand_kwh[keep])


def home_before_midnight(workplace: RawSessions, commute_h: float = RESIDENTIAL_COMMUTE_H) -> np.ndarray:
    """Which drivers of ``workplace`` get home before midnight (``arrival + stay + commute_h < 24`` h),
    i.e. which sessions :func:`residential_sessions` keeps; bool, shape ``(n,)``."""
    if not (np.isfinite(commute_h) and commute_h >= 0):
        raise ValueError(f"residential_sessions: commute_h must be finite and >= 0 hours, got {commute_h!r}")
    return workplace.arrival_h + workplace.stay_h + commute_h < 24.0


@dataclass(frozen=True)
class PeriodParams:
    """Bivariate log-normal of (stay, demand) for arrivals in ``[start_h, end_h)``."""

    start_h: float
    end_h: float
    n: int
    log_stay_h_mean: float
    log_stay_h_std: float
    log_kwh_mean: float
    log_kwh_std: float
    corr: float
    pooled: bool


@dataclass(frozen=True)
class DayTypeParams:
    """Fitted parameters of one day type."""

    n_days: int
    n_sessions: int
    sessions_per_evse_day: float
    daily_intensity_gamma_shape: float | None
    arrival_hour_pmf: tuple[float, ...]
    periods: tuple[PeriodParams, ...]

    def period_of(self, arrival_h: np.ndarray) -> np.ndarray:
        edges = np.array([p.start_h for p in self.periods] + [self.periods[-1].end_h])
        return np.clip(np.searchsorted(edges, arrival_h, side="right") - 1, 0, len(self.periods) - 1)


def _require(doc: dict, key: str, where: str, path: Path | str) -> Any:
    if not isinstance(doc, dict) or key not in doc:
        raise ValueError(f"{path}: missing field {where}{key}")
    return doc[key]


@dataclass(frozen=True)
class SessionModel:
    """EV-session generator; see the module docstring for the model.

    Attributes:
        weekday: parameters for Monday-Friday.
        weekend: parameters for Saturday-Sunday.
        meta: provenance (source, span, fitted date, ...), as stored in the JSON file.
    """

    weekday: DayTypeParams
    weekend: DayTypeParams
    meta: dict

    @classmethod
    def from_json(cls, path: str | Path) -> SessionModel:
        """Read a parameter file written by ``python -m evsafe.data.fit acn``; ``ValueError`` naming
        the file and field when it is malformed."""
        path = Path(path)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"{path}: cannot read session-model JSON ({err})") from err
        return cls.from_dict(doc, source=str(path))

    @classmethod
    def from_dict(cls, doc: dict, source: str = "<dict>") -> SessionModel:
        day_types = _require(doc, "day_types", "", source)
        parsed = {}
        for name in ("weekday", "weekend"):
            d = _require(day_types, name, "day_types.", source)
            where = f"day_types.{name}."
            pmf = np.asarray(_require(d, "arrival_hour_pmf", where, source), dtype=float)
            if pmf.shape != (24,) or np.any(pmf < 0) or abs(pmf.sum() - 1) > 1e-6:
                raise ValueError(f"{source}: {where}arrival_hour_pmf must be 24 non-negative values summing to 1")
            periods = []
            for j, p in enumerate(_require(d, "periods", where, source)):
                w = f"{where}periods[{j}]."
                vals = {k: _require(p, k, w, source) for k in (
                    "start_h", "end_h", "n", "log_stay_h_mean", "log_stay_h_std", "log_kwh_mean",
                    "log_kwh_std", "corr", "pooled")}
                if not (vals["log_stay_h_std"] > 0 and vals["log_kwh_std"] > 0 and -1 < vals["corr"] < 1):
                    raise ValueError(f"{source}: {w} needs std > 0 and -1 < corr < 1")
                periods.append(PeriodParams(**{k: (bool(v) if k == "pooled" else int(v) if k == "n" else float(v))
                                               for k, v in vals.items()}))
            rate = float(_require(d, "sessions_per_evse_day", where, source))
            if not (np.isfinite(rate) and rate >= 0):
                raise ValueError(f"{source}: {where}sessions_per_evse_day must be >= 0, got {rate!r}")
            shape = d.get("daily_intensity_gamma_shape")
            if shape is not None and not (float(shape) > 0):
                raise ValueError(f"{source}: {where}daily_intensity_gamma_shape must be > 0 or null")
            parsed[name] = DayTypeParams(
                n_days=int(_require(d, "n_days", where, source)),
                n_sessions=int(_require(d, "n_sessions", where, source)),
                sessions_per_evse_day=rate,
                daily_intensity_gamma_shape=None if shape is None else float(shape),
                arrival_hour_pmf=tuple(float(x) for x in pmf),
                periods=tuple(periods),
            )
        meta = {k: v for k, v in doc.items() if k != "day_types"}
        return cls(parsed["weekday"], parsed["weekend"], meta)

    @classmethod
    def default(cls) -> SessionModel:
        """The committed fit (``evsafe/data/params/acn_sessions.json``)."""
        return _default_session_model()

    def params(self, weekday: int) -> DayTypeParams:
        """Parameters for day of week ``weekday`` (0 = Monday ... 6 = Sunday)."""
        if not 0 <= weekday <= 6:
            raise ValueError(f"weekday must lie in 0..6, got {weekday!r}")
        return self.weekday if weekday < 5 else self.weekend

    def sample_intensity(self, rng: np.random.Generator, weekday: int) -> float:
        """Site-wide daily intensity factor ``g`` (mean 1) for one day."""
        k = self.params(weekday).daily_intensity_gamma_shape
        return 1.0 if k is None else float(rng.gamma(k, 1.0 / k))

    def sample(self, rng: np.random.Generator, weekday: int, n_chargers: int, intensity: float = 1.0) -> RawSessions:
        """Draw the sessions of one station-day.

        Args:
            rng: random generator.
            weekday: day of week, 0 = Monday.
            n_chargers: chargers at the station (expected count scales with it).
            intensity: the day's site-wide factor from :meth:`sample_intensity`.

        Returns:
            :class:`RawSessions`, sorted by arrival.
        """
        p = self.params(weekday)
        n = int(rng.poisson(p.sessions_per_evse_day * n_chargers * intensity))
        return self.sample_n(rng, weekday, n)

    def sample_n(self, rng: np.random.Generator, weekday: int, n: int) -> RawSessions:
        """Draw ``n`` sessions (arrival, stay, demand) of day type ``weekday``, sorted by arrival."""
        p = self.params(weekday)
        hour = rng.choice(24, size=n, p=np.asarray(p.arrival_hour_pmf))
        arrival_h = np.sort(hour + rng.random(n))
        period = p.period_of(arrival_h)
        z = rng.standard_normal((n, 2))
        stay = np.empty(n)
        kwh = np.empty(n)
        for j, pp in enumerate(p.periods):
            m = period == j
            z1 = z[m, 0]
            z2 = pp.corr * z1 + np.sqrt(1 - pp.corr**2) * z[m, 1]
            stay[m] = np.exp(pp.log_stay_h_mean + pp.log_stay_h_std * z1)
            kwh[m] = np.exp(pp.log_kwh_mean + pp.log_kwh_std * z2)
        return RawSessions(arrival_h, stay, kwh)


@lru_cache(maxsize=1)
def _default_session_model() -> SessionModel:
    ref = resources.files("evsafe.data") / "params" / "acn_sessions.json"
    with resources.as_file(ref) as path:
        return SessionModel.from_json(path)
