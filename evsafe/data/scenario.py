"""The scenario contract: everything the grid simulator reads for one day.

A :class:`Scenario` is one operating day on a fixed time grid of ``n_steps`` steps of
``dt_h`` hours each (default 96 x :data:`DEFAULT_DT_H` = 0.25 h, starting at local
midnight). Step ``t`` covers the interval ``[t * dt_h, (t + 1) * dt_h)`` hours after
midnight. Every array is a read-only numpy array; units are in the field names.

EV sessions (:class:`EVSessions`) are stored column-wise, one entry per EV that got a
charger. An EV is connected during steps ``arrival_step <= t < departure_step`` and
leaves at the start of step ``departure_step`` (so ``departure_step == n_steps`` means
it leaves at the end of the day); its unmet-demand penalty (paper eq. 12) is assessed
when it leaves. EVs that found every charger of their station busy are kept in
``Scenario.turned_away`` with ``charger == -1``, never silently dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

#: Default step length, hours (96 steps of 15 min a day): the one home of the default of
#: ``EVChargingGridConfig.dt_h``, ``ScenarioSet.default(dt_h=...)`` and
#: ``ScenarioSet.from_files(dt_h=...)``.
DEFAULT_DT_H = 0.25


def _frozen(array: np.ndarray, dtype) -> np.ndarray:
    out = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class EVSessions:
    """EV sessions of one day, column-wise (every field has shape ``(n_ev,)``).

    Attributes:
        station: station index (position in the station layout), int.
        charger: charger index within the station, int (``-1`` for turned-away EVs).
        arrival_step: first step the EV is connected, int in ``[0, n_steps)``.
        departure_step: step at whose start the EV leaves, int in ``(arrival_step, n_steps]``.
        e_arrival_kwh: battery energy on arrival, kWh.
        e_target_kwh: energy level the user wants at departure, kWh
            (``E^dem`` of eq. 12; arrival energy + requested energy, capped by what the
            charger can deliver during the stay and by ``e_max_kwh``).
        capacity_kwh: battery capacity ``E^cap``, kWh (eq. 6).
        e_min_kwh: lowest allowed energy level while connected ``E^min``, kWh (eq. 5).
        e_max_kwh: highest allowed energy level while connected ``E^max``, kWh (eq. 5).
        eta_ch: charging efficiency ``eta^ch`` in (0, 1] (eq. 4).
        eta_dis: discharging efficiency ``eta^disch`` in (0, 1] (eq. 4).
        e_requested_kwh: energy the user asked for before any cap, kWh (>= 0; the
            ACN ``kwh_requested``/``kwh_delivered`` or the generator's draw). Optional:
            defaults to ``e_target_kwh - e_arrival_kwh`` (nothing capped). Where it exceeds
            ``e_target_kwh - e_arrival_kwh`` the demand was capped by the stay or the
            battery window, and the difference is the capped-off energy.
    """

    station: np.ndarray
    charger: np.ndarray
    arrival_step: np.ndarray
    departure_step: np.ndarray
    e_arrival_kwh: np.ndarray
    e_target_kwh: np.ndarray
    capacity_kwh: np.ndarray
    e_min_kwh: np.ndarray
    e_max_kwh: np.ndarray
    eta_ch: np.ndarray
    eta_dis: np.ndarray
    e_requested_kwh: np.ndarray | None = None

    _INT_FIELDS = ("station", "charger", "arrival_step", "departure_step")

    def __post_init__(self) -> None:
        if self.e_requested_kwh is None:
            requested = np.asarray(self.e_target_kwh, dtype=np.float64) - np.asarray(self.e_arrival_kwh, dtype=np.float64)
            object.__setattr__(self, "e_requested_kwh", requested)
        n = None
        for f in fields(self):
            dtype = np.int64 if f.name in self._INT_FIELDS else np.float64
            value = _frozen(getattr(self, f.name), dtype)
            if value.ndim != 1:
                raise ValueError(f"EVSessions.{f.name} must be 1-D, got shape {value.shape}")
            if n is None:
                n = value.shape[0]
            elif value.shape[0] != n:
                raise ValueError(
                    f"EVSessions.{f.name} has {value.shape[0]} entries, expected {n} like the other fields"
                )
            if dtype is np.float64 and not np.all(np.isfinite(value)):
                raise ValueError(f"EVSessions.{f.name} contains non-finite values")
            object.__setattr__(self, f.name, value)
        if np.any(self.departure_step <= self.arrival_step):
            raise ValueError("EVSessions: every departure_step must be > arrival_step")
        if np.any(self.e_min_kwh > self.e_arrival_kwh + 1e-9) or np.any(
            self.e_arrival_kwh > self.e_max_kwh + 1e-9
        ):
            raise ValueError("EVSessions: e_arrival_kwh must lie in [e_min_kwh, e_max_kwh]")
        if np.any(self.e_target_kwh > self.e_max_kwh + 1e-9):
            raise ValueError("EVSessions: e_target_kwh must be <= e_max_kwh")
        if np.any(self.e_max_kwh > self.capacity_kwh + 1e-9):
            raise ValueError("EVSessions: e_max_kwh must be <= capacity_kwh")
        if np.any(self.e_requested_kwh < self.e_target_kwh - self.e_arrival_kwh - 1e-9):
            raise ValueError("EVSessions: e_requested_kwh must be >= e_target_kwh - e_arrival_kwh")
        for name in ("eta_ch", "eta_dis"):
            eta = getattr(self, name)
            if np.any(eta <= 0) or np.any(eta > 1):
                raise ValueError(f"EVSessions.{name} must lie in (0, 1]")

    def __len__(self) -> int:
        return int(self.station.shape[0])

    @classmethod
    def empty(cls) -> EVSessions:
        z = np.zeros(0)
        return cls(z, z, z, z + 1, z, z, z, z, z, z + 1, z + 1)


@dataclass(frozen=True)
class Scenario:
    """One day of exogenous inputs for the grid simulator.

    Attributes:
        name: identifier, e.g. the calendar date ``"2020-01-06"`` or ``"synthetic-017"``.
        dt_h: step length, hours.
        buy_aud_per_kwh: retail buy price ``kappa^buy``, shape ``(n_steps,)``, AUD/kWh (the TOU
            tariff, or the day's wholesale price plus an adder, ``evsafe.data.tariffs``).
        sell_aud_per_kwh: wholesale sell price ``kappa^sell``, shape ``(n_steps,)``, AUD/kWh
            (may be negative: real wholesale prices are).
        trade_aud_per_kwh: inter-station trading price = midpoint of buy and sell,
            shape ``(n_steps,)``, AUD/kWh.
        pv_kw: PV generation per station, shape ``(n_steps, n_stations)``, kW (step mean).
        base_load_multiplier: factor applied to every case33bw nominal load (P and Q),
            shape ``(n_steps,)``, dimensionless.
        sessions: EVs that got a charger.
        turned_away: EVs that found all chargers of their station busy (``charger == -1``).
        weekday: ``0`` = Monday ... ``6`` = Sunday.
        simbench_day: the day of the SimBench year 2016 (0 = 1 January) whose base-load mix
            ``base_load_multiplier`` was made from, or ``None`` (a day not drawn from SimBench);
            a network's own load profiles are read on this day (``base_load: network``,
            docs/networks.md). ``ScenarioSet.default`` and ``from_files`` set it.
        buy_forecast_aud_per_kwh: what a controller knows of the buy price before the day,
            shape ``(n_steps,)``, AUD/kWh, or ``None``: the tariff is published in advance and
            ``buy_aud_per_kwh`` itself is known (the TOU tariff). For a spot pass-through tariff
            the embedded default sets the train days' mean buy price per step. Observations
            (the extended observation's look-ahead), the MPC and the rule read future buy
            prices from :attr:`buy_ahead_aud_per_kwh`; the current step's price is observed.
    """

    name: str
    dt_h: float
    buy_aud_per_kwh: np.ndarray
    sell_aud_per_kwh: np.ndarray
    trade_aud_per_kwh: np.ndarray
    pv_kw: np.ndarray
    base_load_multiplier: np.ndarray
    sessions: EVSessions
    turned_away: EVSessions
    weekday: int = 0
    simbench_day: int | None = None
    buy_forecast_aud_per_kwh: np.ndarray | None = None

    def __post_init__(self) -> None:
        day = self.simbench_day
        if day is not None and (isinstance(day, bool) or not isinstance(day, (int, np.integer)) or not 0 <= day < 366):
            raise ValueError(f"Scenario {self.name!r}: simbench_day must be None or an int in [0, 366), got {day!r}")
        if day is not None:
            object.__setattr__(self, "simbench_day", int(day))
        if not (np.isfinite(self.dt_h) and self.dt_h > 0):
            raise ValueError(f"Scenario {self.name!r}: dt_h must be > 0 hours, got {self.dt_h!r}")
        for name in ("buy_aud_per_kwh", "sell_aud_per_kwh", "trade_aud_per_kwh", "base_load_multiplier"):
            value = _frozen(getattr(self, name), np.float64)
            if value.ndim != 1:
                raise ValueError(f"Scenario {self.name!r}: {name} must be 1-D, got shape {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"Scenario {self.name!r}: {name} contains non-finite values")
            object.__setattr__(self, name, value)
        n = self.buy_aud_per_kwh.shape[0]
        for name in ("sell_aud_per_kwh", "trade_aud_per_kwh", "base_load_multiplier"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"Scenario {self.name!r}: {name} must have {n} steps like buy_aud_per_kwh")
        if self.buy_forecast_aud_per_kwh is not None:
            forecast = _frozen(self.buy_forecast_aud_per_kwh, np.float64)
            if forecast.shape != (n,) or not np.all(np.isfinite(forecast)):
                raise ValueError(f"Scenario {self.name!r}: buy_forecast_aud_per_kwh must be None or {n} finite "
                                 f"values, got shape {forecast.shape}")
            object.__setattr__(self, "buy_forecast_aud_per_kwh", forecast)
        pv = _frozen(self.pv_kw, np.float64)
        if pv.ndim != 2 or pv.shape[0] != n:
            raise ValueError(f"Scenario {self.name!r}: pv_kw must have shape ({n}, n_stations), got {pv.shape}")
        if not np.all(np.isfinite(pv)) or np.any(pv < 0):
            raise ValueError(f"Scenario {self.name!r}: pv_kw must be finite and >= 0")
        object.__setattr__(self, "pv_kw", pv)
        if np.any(self.base_load_multiplier < 0):
            raise ValueError(f"Scenario {self.name!r}: base_load_multiplier must be >= 0")
        for label, s in (("sessions", self.sessions), ("turned_away", self.turned_away)):
            if len(s) and (s.departure_step.max() > n or s.arrival_step.min() < 0):
                raise ValueError(f"Scenario {self.name!r}: {label} steps must lie in [0, {n}]")
            if len(s) and (s.station.min() < 0 or s.station.max() >= self.n_stations):
                raise ValueError(f"Scenario {self.name!r}: {label} station index out of range")

    @property
    def n_steps(self) -> int:
        return int(self.buy_aud_per_kwh.shape[0])

    @property
    def buy_ahead_aud_per_kwh(self) -> np.ndarray:
        """The buy price known before the day, per step, AUD/kWh, shape ``(n_steps,)``:
        :attr:`buy_forecast_aud_per_kwh`, or :attr:`buy_aud_per_kwh` for a published tariff."""
        return self.buy_aud_per_kwh if self.buy_forecast_aud_per_kwh is None else self.buy_forecast_aud_per_kwh

    @property
    def n_stations(self) -> int:
        return int(self.pv_kw.shape[1])
