"""Base-load and PV profiles from the SimBench data shipped inside the ``simbench`` package.

The ``simbench`` pip package (Meinecke et al., "SimBench - A Benchmark Dataset of Electric
Power Systems to Compare Innovative Solutions Based on Power Flow Analysis", Energies 2020)
carries its complete data set as CSV files under
``site-packages/simbench/networks/1-complete_data-mixed-all-0-sw/``:

* ``LoadProfile.csv``: 35,136 rows = 366 days x 96 quarter-hours of calendar year 2016,
  ``;``-separated, one ``<profile>_pload`` / ``<profile>_qload`` column pair per load
  profile, values normalised by the profile's peak;
* ``RESProfile.csv``: same time axis, ``PV1`` ... ``PV8`` are PV generation profiles in
  per-unit of installed peak power.

Reading needs no network. The raw columns are read once per process through
:func:`functools.lru_cache` on a pure loader returning read-only arrays.

Base-load mix (a modelling choice, documented in docs/data.md): the household profiles
:data:`HOUSEHOLD_PROFILES` and the commercial profile :data:`COMMERCIAL_PROFILES` are each
normalised to an annual mean of 1, averaged within their group, and mixed with energy
share :data:`HOUSEHOLD_SHARE` households / ``1 - HOUSEHOLD_SHARE`` commercial; the mix is
then divided by its annual maximum so that its peak quarter-hour is 1.

Per-load profiles (the SimBench networks' own base load, ``base_load: network``,
docs/networks.md): :func:`load_profile_steps` gives any ``LoadProfile.csv`` profile per unit of
its own annual mean active power, and :func:`mix_steps` the mix at annual mean 1, the reference
a scenario's ``base_load_multiplier`` is read against (:func:`evsafe.data.base_load.base_load_kw`).
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from datetime import date, timedelta
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from evsafe.data.resample import resample_power_kw, steps_per_day

#: Calendar year of the SimBench profiles (a leap year: 366 days).
SIMBENCH_YEAR = 2016
#: Days in the SimBench year.
SIMBENCH_DAYS = 366
#: Step of the SimBench profiles, hours.
SIMBENCH_DT_H = 0.25
#: SimBench household profiles used for the base-load mix (BDEW-type H0 variants).
HOUSEHOLD_PROFILES: tuple[str, ...] = ("H0-A", "H0-B", "H0-C", "H0-G", "H0-H", "H0-L")
#: SimBench commercial profile used for the base-load mix (BDEW G0, general commercial).
COMMERCIAL_PROFILES: tuple[str, ...] = ("G0-A",)
#: Energy share of households in the base-load mix (the rest is commercial).
HOUSEHOLD_SHARE = 0.6
#: SimBench PV profile used for station PV (per-unit of kWp).
PV_PROFILE = "PV3"

_DATA_FOLDER = "1-complete_data-mixed-all-0-sw"


def simbench_data_dir() -> Path:
    """Folder of the SimBench complete data set inside the installed ``simbench`` package."""
    # Locate the package without importing it (importing simbench pulls in pandapower).
    spec = importlib.util.find_spec("simbench")
    if spec is None or not spec.submodule_search_locations:
        raise ValueError("the simbench package is not installed (pip install simbench)")
    folder = Path(next(iter(spec.submodule_search_locations))).resolve() / "networks" / _DATA_FOLDER
    if not folder.is_dir():
        raise ValueError(
            f"{folder}: SimBench data folder not found; the installed simbench package "
            f"does not ship its CSV profiles"
        )
    return folder


@lru_cache(maxsize=8)
def read_simbench_columns(filename: str, columns: tuple[str, ...]) -> np.ndarray:
    """Read columns of a SimBench profile CSV.

    Args:
        filename: ``"LoadProfile.csv"`` or ``"RESProfile.csv"``.
        columns: column names.

    Returns:
        read-only array, shape ``(35136, len(columns))`` (quarter-hours of 2016).
    """
    path = simbench_data_dir() / filename
    if not path.is_file():
        raise ValueError(f"{path}: SimBench profile file not found")
    header = pd.read_csv(path, sep=";", nrows=0).columns
    missing = [c for c in columns if c not in header]
    if missing:
        raise ValueError(f"{path}: missing column(s) {missing}")
    frame = pd.read_csv(path, sep=";", usecols=["time", *columns])
    n = SIMBENCH_DAYS * 96
    if len(frame) != n or frame["time"].iloc[0] != "01.01.2016 00:00" or frame["time"].iloc[-1] != "31.12.2016 23:45":
        raise ValueError(f"{path}: expected {n} quarter-hours 01.01.2016 00:00 ... 31.12.2016 23:45")
    values = frame[list(columns)].to_numpy(dtype=np.float64)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{path}: non-finite values in columns {list(columns)}")
    values.setflags(write=False)
    return values


@lru_cache(maxsize=2)
def _mix_annual_mean_1() -> np.ndarray:
    """The household/commercial mix before its peak normalisation: annual mean 1, shape ``(35136,)``."""
    names = HOUSEHOLD_PROFILES + COMMERCIAL_PROFILES
    raw = read_simbench_columns("LoadProfile.csv", tuple(f"{p}_pload" for p in names))
    normalised = raw / raw.mean(axis=0)
    n_h = len(HOUSEHOLD_PROFILES)
    mix = HOUSEHOLD_SHARE * normalised[:, :n_h].mean(axis=1) + (1 - HOUSEHOLD_SHARE) * normalised[:, n_h:].mean(axis=1)
    mix.setflags(write=False)
    return mix


@lru_cache(maxsize=2)
def base_load_shape() -> np.ndarray:
    """Household/commercial load mix for the SimBench year, peak 1.

    Returns:
        read-only array, shape ``(366, 96)``, dimensionless (annual maximum = 1).
    """
    mix = _mix_annual_mean_1()
    mix = (mix / mix.max()).reshape(SIMBENCH_DAYS, 96)
    mix.setflags(write=False)
    return mix


def mix_steps(day_index: int, dt_h: float) -> np.ndarray:
    """The base-load mix of one SimBench day at annual mean 1 (not peak 1), step means,
    shape ``(24 / dt_h,)``, dimensionless: the reference that a scenario's
    ``base_load_multiplier`` is read against by :func:`load_profile_steps`' callers."""
    steps_per_day(dt_h)
    simbench_date(day_index)
    day = _mix_annual_mean_1().reshape(SIMBENCH_DAYS, 96)[day_index]
    return resample_power_kw(day, SIMBENCH_DT_H, dt_h)


@lru_cache(maxsize=1)
def load_profile_names() -> frozenset[str]:
    """Names of the load profiles of ``LoadProfile.csv`` (those with both a ``_pload`` and a
    ``_qload`` column): ``H0-A``, ``G0-M``, ``lv_semiurb4``, ``mv_rural``, ... (96 in simbench 1.6)."""
    path = simbench_data_dir() / "LoadProfile.csv"
    if not path.is_file():
        raise ValueError(f"{path}: SimBench profile file not found")
    header = set(pd.read_csv(path, sep=";", nrows=0).columns)
    return frozenset(c[: -len("_pload")] for c in header if c.endswith("_pload") and c[: -len("_pload")] + "_qload" in header)


@lru_cache(maxsize=8)
def _load_profiles_mean_1(names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    raw = read_simbench_columns("LoadProfile.csv", tuple(f"{n}_pload" for n in names) + tuple(f"{n}_qload" for n in names))
    k = len(names)
    mean_p = raw[:, :k].mean(axis=0)
    if np.any(mean_p <= 0):
        bad = [n for n, m in zip(names, mean_p, strict=True) if m <= 0]
        raise ValueError(f"SimBench load profile(s) {bad}: annual mean active power is not > 0")
    p = (raw[:, :k] / mean_p).reshape(SIMBENCH_DAYS, 96, k)
    q = (raw[:, k:] / mean_p).reshape(SIMBENCH_DAYS, 96, k)
    p.setflags(write=False)
    q.setflags(write=False)
    return p, q


def load_profile_steps(names: Sequence[str], day_index: int, dt_h: float) -> tuple[np.ndarray, np.ndarray]:
    """SimBench load profiles on one day, each per unit of its own annual mean active power.

    Args:
        names: profile names (:func:`load_profile_names`), e.g. ``("lv_semiurb4", "G2-A")``.
        day_index: SimBench day, 0 = 2016-01-01.
        dt_h: step, hours.

    Returns:
        ``(p, q)``, each shape ``(24 / dt_h, len(names))``, dimensionless step means:
        ``<name>_pload / mean_year(<name>_pload)`` and ``<name>_qload / mean_year(<name>_pload)``
        (the same factor for P and Q, so SimBench's power factor of each step is kept).

    Raises:
        ValueError: a name that is not a profile of ``LoadProfile.csv`` (named), a bad day or step.
    """
    names = tuple(names)
    unknown = sorted(set(names) - load_profile_names())
    if unknown:
        raise ValueError(f"unknown SimBench load profile(s) {unknown} (LoadProfile.csv has {len(load_profile_names())} "
                         f"profiles, e.g. {sorted(load_profile_names())[:4]})")
    steps_per_day(dt_h)
    simbench_date(day_index)
    p, q = _load_profiles_mean_1(names)
    return (resample_power_kw(p[day_index], SIMBENCH_DT_H, dt_h), resample_power_kw(q[day_index], SIMBENCH_DT_H, dt_h))


def pv_shape() -> np.ndarray:
    """SimBench PV profile :data:`PV_PROFILE`, per-unit of kWp, shape ``(366, 96)`` (read-only)."""
    return read_simbench_columns("RESProfile.csv", (PV_PROFILE,))[:, 0].reshape(SIMBENCH_DAYS, 96)


def simbench_date(day_index: int) -> date:
    """Calendar date of SimBench day ``day_index`` (0 = 2016-01-01)."""
    if not 0 <= day_index < SIMBENCH_DAYS:
        raise ValueError(f"SimBench day index must lie in [0, {SIMBENCH_DAYS}), got {day_index}")
    return date(SIMBENCH_YEAR, 1, 1) + timedelta(days=day_index)


def simbench_day_index(day: date) -> int:
    """SimBench day with the same month and day as ``day`` (2016 is a leap year, so every date maps)."""
    return (date(SIMBENCH_YEAR, day.month, day.day) - date(SIMBENCH_YEAR, 1, 1)).days


#: How :func:`base_load_multiplier` normalises the mix: ``"daily"`` divides each day by its
#: own peak quarter-hour (every day peaks at the peak multiplier; the intraday shape is
#: SimBench's), ``"annual"`` by the annual peak (days keep their relative level; most days
#: then peak far below the multiplier: median daily peak 0.587 of the annual one).
NORMALISATIONS: tuple[str, ...] = ("daily", "annual")


def base_load_multiplier(
    day_index: int, dt_h: float, peak_multiplier: float, normalisation: str = "daily"
) -> np.ndarray:
    """Per-step base-load multiplier of one SimBench day.

    Args:
        day_index: SimBench day, 0 = 2016-01-01.
        dt_h: step, hours (24 h must be a whole number of steps).
        peak_multiplier: value of the multiplier at the peak quarter-hour (of the day or of
            the year, see ``normalisation``), applied to every case33bw nominal load (P and Q).
        normalisation: ``"daily"`` or ``"annual"``, see :data:`NORMALISATIONS`.

    Returns:
        shape ``(24 / dt_h,)``, dimensionless (step mean of the quarter-hour values, so the
        step maximum can be below ``peak_multiplier`` when ``dt_h > 0.25``).
    """
    if not (np.isfinite(peak_multiplier) and peak_multiplier >= 0):
        raise ValueError(f"peak_multiplier must be finite and >= 0, got {peak_multiplier!r}")
    if normalisation not in NORMALISATIONS:
        raise ValueError(f"normalisation must be one of {NORMALISATIONS}, got {normalisation!r}")
    steps_per_day(dt_h)
    simbench_date(day_index)
    day = base_load_shape()[day_index]
    if normalisation == "daily":
        day = day / day.max()
    return resample_power_kw(day * peak_multiplier, SIMBENCH_DT_H, dt_h)


def pv_kw(day_index: int, dt_h: float, pv_kwp: np.ndarray) -> np.ndarray:
    """PV generation of one SimBench day for stations of the given sizes.

    Args:
        day_index: SimBench day, 0 = 2016-01-01.
        dt_h: step, hours.
        pv_kwp: installed PV per station, shape ``(n_stations,)``, kWp.

    Returns:
        step-mean PV power, shape ``(24 / dt_h, n_stations)``, kW (energy preserving).
    """
    steps_per_day(dt_h)
    simbench_date(day_index)
    pu = resample_power_kw(pv_shape()[day_index], SIMBENCH_DT_H, dt_h)
    return np.maximum(pu, 0.0)[:, None] * np.asarray(pv_kwp, dtype=np.float64)[None, :]


#: Default base-load multiplier at each day's peak quarter-hour (``"daily"`` normalisation),
#: applied to the case33bw nominal loads (P and Q), used by every scenario preset
#: (evsafe.data.presets): the highest level, in steps of 0.01, at which the network with every
#: charger idle has at most 0.5 AC-violating bus-steps per train day of
#: ``ScenarioSet.default(seed=0)`` (experiments/calibrate_presets.py). Numbers, alternatives and
#: history in docs/calibration.md.
DEFAULT_PEAK_LOAD_MULTIPLIER = 0.59
