"""Scenario data: real-data loaders, embedded defaults and the day-by-day scenario contract."""

from evsafe.data.acn import load_acn_sessions
from evsafe.data.aemo import NEM_TZ, load_aemo_prices
from evsafe.data.assignment import assign_sessions
from evsafe.data.battery import BatteryConfig
from evsafe.data.elia import load_elia_solar
from evsafe.data.price_model import WholesalePriceModel
from evsafe.data.resample import (
    resample_power_kw,
    resample_price,
    steps_per_day,
    time_weighted_mean,
)
from evsafe.data.scenario import DEFAULT_DT_H, EVSessions, Scenario
from evsafe.data.scenario_set import (
    DEFAULT_N_DAYS,
    DEFAULT_TEST_FRACTION,
    ScenarioSet,
    split_indices,
)
from evsafe.data.session_model import RawSessions, SessionModel
from evsafe.data.simbench_profiles import (
    DEFAULT_PEAK_LOAD_MULTIPLIER,
    base_load_multiplier,
    base_load_shape,
    pv_kw,
    pv_shape,
)
from evsafe.data.tariffs import (
    BuyTariff,
    SpotPassThroughTariff,
    TOUTariff,
    trade_aud_per_kwh,
    wholesale_aud_per_kwh,
)

__all__ = [
    "DEFAULT_DT_H",
    "DEFAULT_N_DAYS",
    "DEFAULT_PEAK_LOAD_MULTIPLIER",
    "DEFAULT_TEST_FRACTION",
    "NEM_TZ",
    "BatteryConfig",
    "EVSessions",
    "RawSessions",
    "Scenario",
    "ScenarioSet",
    "SessionModel",
    "BuyTariff",
    "SpotPassThroughTariff",
    "TOUTariff",
    "WholesalePriceModel",
    "assign_sessions",
    "base_load_multiplier",
    "base_load_shape",
    "load_acn_sessions",
    "load_aemo_prices",
    "load_elia_solar",
    "pv_kw",
    "pv_shape",
    "resample_power_kw",
    "resample_price",
    "split_indices",
    "steps_per_day",
    "time_weighted_mean",
    "trade_aud_per_kwh",
    "wholesale_aud_per_kwh",
]
