"""Reproducible train / test sets of day scenarios, from the embedded default or from files.

Embedded default (:meth:`ScenarioSet.default`, no files, no network), on the station layout
and base-load level of a preset (:mod:`evsafe.data.presets`, default ``"stressed_spot"``): ``n_days`` distinct
days of the SimBench year 2016 drawn with the seed; each day takes its base-load
multiplier and PV from SimBench (same calendar day), EV sessions from the ACN-fitted
:class:`~evsafe.data.session_model.SessionModel` (weekday/weekend of that date), the
sell price from the AEMO-fitted :class:`~evsafe.data.price_model.WholesalePriceModel`,
the buy price from the preset's tariff (the TOU tariff, or for ``stressed_spot`` the day's
wholesale price plus an adder) and the trade price as their midpoint. Where the tariff is not
published in advance every day also gets ``buy_forecast_aud_per_kwh``: the mean buy price of the
set's train days at each step (:func:`with_buy_forecast`).

From files (:meth:`ScenarioSet.from_files`): see its docstring.

The split shuffles the days with the seed and puts ``round(test_fraction * n_days)`` of
them in ``test`` (at least one when ``test_fraction > 0`` and there are two or more
days); each split keeps chronological order. Same seed, same scenarios.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.data.acn import load_acn_sessions
from evsafe.data.aemo import load_aemo_prices
from evsafe.data.assignment import assign_sessions
from evsafe.data.battery import BatteryConfig
from evsafe.data.elia import load_elia_solar
from evsafe.data.presets import DEFAULT_PRESET, get_preset
from evsafe.data.price_model import WholesalePriceModel
from evsafe.data.resample import resample_power_kw, resample_price, steps_per_day
from evsafe.data.scenario import DEFAULT_DT_H, Scenario
from evsafe.data.session_model import (
    RawSessions,
    SessionModel,
    home_before_midnight,
    residential_sessions,
)
from evsafe.data.simbench_profiles import (
    SIMBENCH_DAYS,
    base_load_multiplier,
    pv_kw,
    simbench_date,
    simbench_day_index,
)
from evsafe.data.tariffs import BuyTariff, trade_aud_per_kwh, wholesale_aud_per_kwh
from evsafe.grid.stations import StationSpec

#: Default number of days of the embedded default (60 train + 15 test with the default split).
DEFAULT_N_DAYS = 75
#: Default share of days held out for testing.
DEFAULT_TEST_FRACTION = 0.2

# Purposes of the seeded random streams (np.random.default_rng([seed, purpose, ...])).
_DAYS, _DAY, _SPLIT, _THIN, _VALIDATION = 0, 1, 2, 3, 4


def _validate(stations: Sequence[StationSpec], dt_h: float, test_fraction: float) -> tuple[StationSpec, ...]:
    stations = tuple(stations)
    if not stations or not all(isinstance(s, StationSpec) for s in stations):
        raise ValueError("stations must be a non-empty sequence of StationSpec")
    steps_per_day(dt_h)
    if not (0 <= test_fraction < 1):
        raise ValueError(f"test_fraction must lie in [0, 1), got {test_fraction!r}")
    return stations


def with_buy_forecast(scenarios: Sequence[Scenario], train: np.ndarray, tariff: BuyTariff) -> list[Scenario]:
    """``scenarios`` with ``buy_forecast_aud_per_kwh`` set to the mean buy price of the ``train``
    days per step, AUD/kWh, when ``tariff`` is not published in advance; unchanged otherwise (the
    buy price itself is known). Only train days enter the forecast.

    Raises:
        ValueError: the tariff is not published in advance and there are no train days (no
            forecast could be made, and the days' own prices would stand in for it).
    """
    if tariff.published_in_advance:
        return list(scenarios)
    if len(train) == 0:
        raise ValueError(f"{type(tariff).__name__} is not published in advance: its forecast is the train days' "
                         f"mean buy price, and this scenario set has no train days (raise n_days or lower test_fraction)")
    forecast = np.mean([scenarios[i].buy_aud_per_kwh for i in train], axis=0)
    return [dataclasses.replace(s, buy_forecast_aud_per_kwh=forecast) for s in scenarios]


def split_indices(n: int, test_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Seeded disjoint split of ``range(n)``; returns sorted ``(train, test)`` index arrays."""
    n_test = int(round(test_fraction * n))
    if test_fraction > 0 and n >= 2:
        n_test = min(max(n_test, 1), n - 1)
    perm = np.random.default_rng([seed, _SPLIT]).permutation(n)
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


@dataclass(frozen=True)
class ScenarioSet:
    """Train and test day scenarios on one station layout and time step.

    Attributes:
        train: training days.
        test: held-out days (disjoint from ``train`` by name).
        stations: the station layout the scenarios were built for.
        dt_h: step length of every scenario, hours.
        source: human-readable provenance (what data, which seed, what was excluded).
    """

    train: tuple[Scenario, ...]
    test: tuple[Scenario, ...]
    stations: tuple[StationSpec, ...]
    dt_h: float
    source: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "train", tuple(self.train))
        object.__setattr__(self, "test", tuple(self.test))
        object.__setattr__(self, "stations", tuple(self.stations))
        names = [s.name for s in self.train + self.test]
        if len(set(names)) != len(names):
            raise ValueError("ScenarioSet: scenario names must be unique and train/test disjoint")
        for s in self.train + self.test:
            if abs(s.dt_h - self.dt_h) > 1e-12:
                raise ValueError(f"ScenarioSet: scenario {s.name!r} has dt_h {s.dt_h}, expected {self.dt_h}")
            if s.n_stations != len(self.stations):
                raise ValueError(f"ScenarioSet: scenario {s.name!r} has {s.n_stations} stations, "
                                 f"expected {len(self.stations)}")

    def days(self, split: str) -> tuple[Scenario, ...]:
        """Scenarios of ``split`` (``"train"`` or ``"test"``)."""
        if split == "train":
            return self.train
        if split == "test":
            return self.test
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")

    def carve_validation(self, n_days: int, seed: int = 0) -> ScenarioSet:
        """A set for model selection: ``n_days`` of the *train* days (seeded choice) become its
        ``test`` split and the rest its ``train`` split; this set's test days are not used.

        Hyperparameters, formulations and calibration are chosen on these validation days, so
        the test days stay for the final table only.

        Raises:
            ValueError: ``n_days`` is not in ``[1, len(train) - 1]``.
        """
        if isinstance(n_days, bool) or not isinstance(n_days, (int, np.integer)) or not 1 <= n_days < len(self.train):
            raise ValueError(
                f"carve_validation: n_days must be an int in [1, {len(self.train) - 1}] "
                f"(the set has {len(self.train)} train days), got {n_days!r}"
            )
        perm = np.random.default_rng([seed, _VALIDATION]).permutation(len(self.train))
        val = np.sort(perm[:n_days])
        rest = np.sort(perm[n_days:])
        return ScenarioSet(
            train=tuple(self.train[i] for i in rest), test=tuple(self.train[i] for i in val),
            stations=self.stations, dt_h=self.dt_h,
            source=f"{self.source}; validation split: {n_days} of its train days (seed {seed}) as test",
        )

    # ------------------------------------------------------------------ embedded default
    @classmethod
    def default(
        cls,
        seed: int = 0,
        stations: Sequence[StationSpec] | None = None,
        dt_h: float = DEFAULT_DT_H,
        n_days: int = DEFAULT_N_DAYS,
        test_fraction: float = DEFAULT_TEST_FRACTION,
        *,
        preset: str = DEFAULT_PRESET,
        peak_load_multiplier: float | None = None,
        load_normalisation: str = "daily",
        tariff: BuyTariff | None = None,
        battery: BatteryConfig | None = None,
        session_model: SessionModel | None = None,
        price_model: WholesalePriceModel | None = None,
    ) -> ScenarioSet:
        """Embedded default scenarios (no files, no network); see the module docstring.

        Args:
            seed: seeds the day choice, sessions, prices, arrival energies and the split.
            stations: station layout; ``None`` = the preset's.
            dt_h: step, hours (24 h must be a whole number of steps); default
                :data:`~evsafe.data.scenario.DEFAULT_DT_H` (0.25 h).
            n_days: number of distinct SimBench days, 2 ... 366.
            test_fraction: share of days in ``test``.
            preset: scenario preset (:mod:`evsafe.data.presets`: ``"paper"``, ``"stressed"`` or
                ``"stressed_spot"``, default :data:`~evsafe.data.presets.DEFAULT_PRESET`): the
                station layout, base-load level and buy tariff used where ``stations`` /
                ``peak_load_multiplier`` / ``tariff`` are ``None``.
            peak_load_multiplier: base-load multiplier at the day's peak quarter-hour; ``None`` =
                the preset's (calibrated in docs/calibration.md).
            load_normalisation: ``"daily"`` (each day peaks at ``peak_load_multiplier``) or
                ``"annual"`` (the SimBench annual peak does), see
                :func:`~evsafe.data.simbench_profiles.base_load_multiplier`.
            tariff: buy tariff (:data:`~evsafe.data.tariffs.BuyTariff`); ``None`` = the preset's.
            battery, session_model, price_model: overrides of the defaults.
        """
        chosen_preset = get_preset(preset)
        stations = _validate(chosen_preset.stations if stations is None else stations, dt_h, test_fraction)
        if peak_load_multiplier is None:
            peak_load_multiplier = chosen_preset.peak_load_multiplier
        if not isinstance(n_days, (int, np.integer)) or not 1 <= n_days <= SIMBENCH_DAYS:
            raise ValueError(f"n_days must be an integer in [1, {SIMBENCH_DAYS}], got {n_days!r}")
        tariff = tariff or chosen_preset.tariff
        battery = battery or BatteryConfig()
        session_model = session_model or SessionModel.default()
        price_model = price_model or WholesalePriceModel.default()
        pv_kwp = np.array([s.pv_kwp for s in stations])
        chosen = np.sort(np.random.default_rng([seed, _DAYS]).choice(SIMBENCH_DAYS, size=n_days, replace=False))
        scenarios = []
        for d in chosen:
            d = int(d)
            date = simbench_date(d)
            rng = np.random.default_rng([seed, _DAY, d])
            sell = resample_price(wholesale_aud_per_kwh(price_model.sample_day(rng)), 1.0, dt_h)
            buy = tariff.day_buy_aud_per_kwh(dt_h, sell)
            sessions, away = _generated_sessions(session_model, rng, date.weekday(), stations, dt_h, battery)
            scenarios.append(Scenario(
                name=f"default-{date.isoformat()}", dt_h=dt_h, buy_aud_per_kwh=buy, sell_aud_per_kwh=sell,
                trade_aud_per_kwh=trade_aud_per_kwh(buy, sell), pv_kw=pv_kw(d, dt_h, pv_kwp),
                base_load_multiplier=base_load_multiplier(d, dt_h, peak_load_multiplier, load_normalisation),
                sessions=sessions, turned_away=away, weekday=date.weekday(), simbench_day=d,
            ))
        train, test = split_indices(len(scenarios), test_fraction, seed)
        scenarios = with_buy_forecast(scenarios, train, tariff)
        source = (
            f"embedded default, preset {preset!r}, seed {seed}: {n_days} SimBench-2016 days (base load peak multiplier "
            f"{peak_load_multiplier}, {load_normalisation} normalisation; PV), sessions from {session_model.meta.get('source', 'session model')} fit "
            f"{session_model.meta.get('span_local')}, sell price from {price_model.meta.get('source', 'price model')} "
            f"fit {price_model.meta.get('span_nem_time')}, {_tariff_label(tariff)}"
        )
        return cls(tuple(scenarios[i] for i in train), tuple(scenarios[i] for i in test), stations, dt_h, source)

    # ------------------------------------------------------------------ user files
    @classmethod
    def from_files(
        cls,
        sessions: str | Path | pd.DataFrame | None = None,
        prices: str | Path | pd.Series | None = None,
        solar: str | Path | pd.Series | None = None,
        seed: int = 0,
        stations: Sequence[StationSpec] | None = None,
        dt_h: float = DEFAULT_DT_H,
        test_fraction: float = DEFAULT_TEST_FRACTION,
        *,
        start: dt.date | str | None = None,
        end: dt.date | str | None = None,
        preset: str = DEFAULT_PRESET,
        peak_load_multiplier: float | None = None,
        load_normalisation: str = "daily",
        tariff: BuyTariff | None = None,
        battery: BatteryConfig | None = None,
        session_model: SessionModel | None = None,
        price_model: WholesalePriceModel | None = None,
    ) -> ScenarioSet:
        """Scenarios from real files; a source left ``None`` comes from the embedded default.

        Args:
            sessions: ACN-Data JSON (or the frame of :func:`~evsafe.data.load_acn_sessions`).
            prices: AEMO price CSV (or the series of :func:`~evsafe.data.load_aemo_prices`).
            solar: Elia solar CSV (or the series of :func:`~evsafe.data.load_elia_solar`).
            seed: seeds session thinning/station choice, arrival energies, defaults and the split.
            stations, dt_h, test_fraction, preset, peak_load_multiplier: as in :meth:`default`
                (``"residential"`` stations turn their real sessions into the drivers' evening
                home sessions, :func:`~evsafe.data.session_model.residential_sessions`).
            start, end: optional inclusive date range of the scenario days.

        Days: one scenario per calendar day of the first given source among sessions,
        prices, solar: for sessions every local date from the first to the last arrival
        (days without sessions included), for prices and solar every complete local day
        (days with missing intervals, and Elia's 23/25-hour DST days, are excluded and
        listed in ``source``). The other given sources use the same calendar date when
        they have it, else their complete days in order, cyclically (the samples in
        ../shared do not overlap in time). Base load is always SimBench (same month and
        day); PV from SimBench when ``solar`` is None.

        Sessions: every session arriving on the day (local wall-clock time) is kept with
        probability ``min(1, total chargers / EVSEs in the file)`` so each charger sees
        the real per-EVSE arrival rate, and goes to a uniformly drawn station; stays past
        midnight end at midnight. Demand = ``kwh_requested`` where given, else
        ``kwh_delivered``.

        Buy price: ``tariff`` (default the preset's) applied to each day's sell price; a tariff
        not published in advance also sets each day's ``buy_forecast_aud_per_kwh`` (the train
        days' mean, as in :meth:`default`).
        """
        chosen_preset = get_preset(preset)
        stations = _validate(chosen_preset.stations if stations is None else stations, dt_h, test_fraction)
        if peak_load_multiplier is None:
            peak_load_multiplier = chosen_preset.peak_load_multiplier
        if sessions is None and prices is None and solar is None:
            raise ValueError("from_files needs at least one of sessions, prices, solar "
                             "(use ScenarioSet.default() for the embedded default)")
        tariff = tariff or chosen_preset.tariff
        battery = battery or BatteryConfig()
        session_model = session_model or SessionModel.default()
        price_model = price_model or WholesalePriceModel.default()
        lo = None if start is None else pd.Timestamp(start).date()
        hi = None if end is None else pd.Timestamp(end).date()
        notes: list[str] = []

        frame = None
        if sessions is not None:
            frame = sessions if isinstance(sessions, pd.DataFrame) else load_acn_sessions(sessions)
            notes.append(f"sessions {sessions if not isinstance(sessions, pd.DataFrame) else 'frame'}")
        price_days: dict[dt.date, np.ndarray] = {}
        if prices is not None:
            series = prices if isinstance(prices, pd.Series) else load_aemo_prices(prices)
            price_days, excluded = _complete_days(series, dt_h, resample_price)
            price_days = {d: wholesale_aud_per_kwh(v) for d, v in price_days.items()}
            notes.append(f"prices {series.attrs.get('source', 'series')} ({len(price_days)} complete days"
                         + (f"; excluded incomplete {excluded}" if excluded else "") + ")")
            if not price_days:
                raise ValueError(f"{series.attrs.get('source', 'prices')}: no complete day of prices")
        solar_days: dict[dt.date, np.ndarray] = {}
        if solar is not None:
            series = solar if isinstance(solar, pd.Series) else load_elia_solar(solar)
            solar_days, excluded = _complete_days(series, dt_h, resample_power_kw)
            notes.append(f"solar {series.attrs.get('source', 'series')} ({len(solar_days)} complete days"
                         + (f"; excluded incomplete/DST {excluded}" if excluded else "") + ")")
            if not solar_days:
                raise ValueError(f"{series.attrs.get('source', 'solar')}: no complete day of solar data")

        if frame is not None:
            if frame.empty:
                raise ValueError("sessions: no charging sessions")
            first, last = frame["arrival"].min().date(), frame["arrival"].max().date()
            days = list(pd.date_range(first, last, freq="D").date)
        elif price_days:
            days = sorted(price_days)
        else:
            days = sorted(solar_days)
        days = [d for d in days if (lo is None or d >= lo) and (hi is None or d <= hi)]
        if not days:
            raise ValueError(f"no scenario day in the requested range {lo} .. {hi}")

        def pick(table: dict[dt.date, np.ndarray], k: int, day: dt.date) -> np.ndarray:
            if day in table:
                return table[day]
            ordered = sorted(table)
            return table[ordered[k % len(ordered)]]

        if frame is not None:
            n_evse = int(frame["station_id"].nunique())
            total_chargers = sum(s.n_chargers for s in stations)
            keep_prob = min(1.0, total_chargers / n_evse)
            notes.append(f"session keep probability {keep_prob:.4f} = min(1, {total_chargers} chargers / {n_evse} EVSEs)")
            local_day = frame["arrival"].dt.date
            arrival_h = (frame["arrival"].dt.hour + frame["arrival"].dt.minute / 60
                         + frame["arrival"].dt.second / 3600).to_numpy()
            stay_h = ((frame["departure"] - frame["arrival"]).dt.total_seconds() / 3600).to_numpy()
            demand = frame["kwh_requested"].where(frame["kwh_requested"].notna(), frame["kwh_delivered"]).to_numpy()
        pv_kwp = np.array([s.pv_kwp for s in stations])
        scenarios = []
        for k, day in enumerate(days):
            rng = np.random.default_rng([seed, _THIN, day.toordinal()])
            sb = simbench_day_index(day)
            sell = pick(price_days, k, day) if price_days else resample_price(
                wholesale_aud_per_kwh(price_model.sample_day(rng)), 1.0, dt_h)
            pv = pick(solar_days, k, day)[:, None] * pv_kwp[None, :] if solar_days else pv_kw(sb, dt_h, pv_kwp)
            buy = tariff.day_buy_aud_per_kwh(dt_h, sell)
            if frame is not None:
                idx = np.flatnonzero((local_day == day).to_numpy())
                keep = idx[rng.random(idx.size) < keep_prob]
                station = rng.integers(len(stations), size=keep.size)
                arr_k, stay_k, dem_k, station = _at_home(arrival_h[keep], stay_h[keep], demand[keep], station,
                                                         stations)
                ev, away = assign_sessions(arr_k, stay_k, dem_k, station, stations, dt_h, battery, rng)
            else:
                ev, away = _generated_sessions(session_model, rng, day.weekday(), stations, dt_h, battery)
            scenarios.append(Scenario(
                name=day.isoformat(), dt_h=dt_h, buy_aud_per_kwh=buy, sell_aud_per_kwh=sell,
                trade_aud_per_kwh=trade_aud_per_kwh(buy, sell), pv_kw=pv,
                base_load_multiplier=base_load_multiplier(sb, dt_h, peak_load_multiplier, load_normalisation),
                sessions=ev, turned_away=away, weekday=day.weekday(), simbench_day=sb,
            ))
        train, test = split_indices(len(scenarios), test_fraction, seed)
        scenarios = with_buy_forecast(scenarios, train, tariff)
        source = f"from files, preset {preset!r}, seed {seed}, {len(days)} days {days[0]} .. {days[-1]}: " + "; ".join(notes)
        return cls(tuple(scenarios[i] for i in train), tuple(scenarios[i] for i in test), stations, dt_h, source)


def _tariff_label(tariff: BuyTariff) -> str:
    if tariff.published_in_advance:
        return "TOU buy tariff"
    return f"spot pass-through buy tariff (wholesale + {tariff.adder_aud_per_kwh} AUD/kWh)"


def _at_home(arrival_h: np.ndarray, stay_h: np.ndarray, demand_kwh: np.ndarray, station: np.ndarray,
             stations: tuple[StationSpec, ...]):
    """Real sessions drawn for ``"residential"`` stations become their drivers' evening home
    sessions (:func:`~evsafe.data.session_model.residential_sessions`); the others are unchanged."""
    home = np.array([stations[k].session_profile == "residential" for k in station], dtype=bool)
    if not home.any():
        return arrival_h, stay_h, demand_kwh, station
    work = RawSessions(arrival_h[home], stay_h[home], demand_kwh[home])
    evening = residential_sessions(work)
    back = np.flatnonzero(home)[home_before_midnight(work)]  # the rows residential_sessions kept, in order
    arr, stay = arrival_h.copy(), stay_h.copy()
    arr[back], stay[back] = evening.arrival_h, evening.stay_h
    keep = ~home
    keep[back] = True
    return arr[keep], stay[keep], demand_kwh[keep], station[keep]


def _generated_sessions(model: SessionModel, rng: np.random.Generator, weekday: int,
                        stations: tuple[StationSpec, ...], dt_h: float, battery: BatteryConfig):
    intensity = model.sample_intensity(rng, weekday)
    parts = [model.sample(rng, weekday, s.n_chargers, intensity) for s in stations]
    parts = [residential_sessions(p) if s.session_profile == "residential" else p for p, s in zip(parts, stations, strict=True)]
    station = np.concatenate([np.full(p.arrival_h.size, i) for i, p in enumerate(parts)])
    return assign_sessions(
        np.concatenate([p.arrival_h for p in parts]), np.concatenate([p.stay_h for p in parts]),
        np.concatenate([p.demand_kwh for p in parts]), station, stations, dt_h, battery, rng,
    )


def _complete_days(series: pd.Series, dt_h: float, resample) -> tuple[dict[dt.date, np.ndarray], list[str]]:
    """Split a regular tz-aware series into complete local days resampled to ``dt_h``.

    A day is complete when it has exactly ``24 h / interval`` samples, each one interval
    after the previous, starting at local midnight (so DST days of 23/25 h are not).
    """
    interval_h = float(series.attrs.get("interval_h") or 0.0)
    if not interval_h > 0:
        raise ValueError("series needs attrs['interval_h'] > 0 (use the evsafe.data loaders)")
    per_day = int(round(24.0 / interval_h))
    out: dict[dt.date, np.ndarray] = {}
    excluded: list[str] = []
    step_ns = int(round(interval_h * 3.6e12))
    for day, s in series.groupby(series.index.date):
        idx = s.index
        ok = (len(s) == per_day and idx[0].hour == 0 and idx[0].minute == 0
              and np.all(np.diff(idx.asi8) == step_ns))
        if ok:
            out[day] = resample(s.to_numpy(dtype=np.float64), interval_h, dt_h)
        else:
            excluded.append(day.isoformat())
    return out, excluded
