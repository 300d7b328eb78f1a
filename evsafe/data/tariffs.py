"""Electricity prices seen by the charging stations (paper section V).

* buy: a retail time-of-use (TOU) tariff (the paper's), or a dynamic tariff that passes the
  wholesale price through (:class:`SpotPassThroughTariff`, the ``stressed_spot`` preset), AUD/kWh;
* sell: the wholesale spot price (AEMO regional reference price), AUD/kWh;
* trade: the inter-station trading price = midpoint of buy and sell.

A buy tariff is one of :data:`BuyTariff`. Both give a day's buy price per step through
``day_buy_aud_per_kwh(dt_h, sell_aud_per_kwh)``; ``published_in_advance`` says whether that
price is known before the day (a TOU tariff is; a spot pass-through is not, and what a
controller may know of it in advance is a forecast, ``Scenario.buy_forecast_aud_per_kwh``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from evsafe.data.resample import resample_price, steps_per_day


@dataclass(frozen=True)
class TOUTariff:
    """Three-rate retail time-of-use tariff, the same every day of the week.

    Windows are half-open hour ranges ``[start_h, end_h)`` of local wall-clock time;
    every hour not in a peak or shoulder window is off-peak.

    The default values are ActewAGL's ACT "Home Time-of-use" residential plan,
    *ACT electricity prices, schedule of charges from 1 July 2021* (ActewAGL Retail,
    document AAR2079-01-07-21): peak 34.0300 c/kWh, shoulder 23.6200 c/kWh, off-peak
    19.9500 c/kWh, GST exclusive (37.4330 / 25.9820 / 21.9450 c/kWh GST inclusive);
    peak 7-9 am and 5-8 pm, shoulder 9 am-5 pm and 8-10 pm, off-peak all other times,
    every day (AEST). GST-exclusive rates are used so that buy and sell (AEMO RRP, ex-GST)
    are on the same basis. The numbers were read from a copy of that published schedule;
    they are the 2021-22 rates, indicative of an Australian TOU tariff, not current ones.

    Attributes:
        peak_aud_per_kwh: peak energy rate, AUD/kWh.
        shoulder_aud_per_kwh: shoulder energy rate, AUD/kWh.
        offpeak_aud_per_kwh: off-peak energy rate, AUD/kWh.
        peak_windows_h: peak hour ranges.
        shoulder_windows_h: shoulder hour ranges.
    """

    #: the tariff is published: every step's price is known before the day
    published_in_advance: ClassVar[bool] = True

    peak_aud_per_kwh: float = 0.34030
    shoulder_aud_per_kwh: float = 0.23620
    offpeak_aud_per_kwh: float = 0.19950
    peak_windows_h: tuple[tuple[float, float], ...] = ((7.0, 9.0), (17.0, 20.0))
    shoulder_windows_h: tuple[tuple[float, float], ...] = ((9.0, 17.0), (20.0, 22.0))

    def __post_init__(self) -> None:
        for name in ("peak_aud_per_kwh", "shoulder_aud_per_kwh", "offpeak_aud_per_kwh"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"TOUTariff.{name} must be finite, got {value!r}")
        hours = np.zeros(24 * 60, dtype=int)
        for name in ("peak_windows_h", "shoulder_windows_h"):
            for window in getattr(self, name):
                if len(window) != 2 or not (0 <= window[0] < window[1] <= 24):
                    raise ValueError(f"TOUTariff.{name}: window {window!r} must satisfy 0 <= start < end <= 24 h")
                a, b = int(round(window[0] * 60)), int(round(window[1] * 60))
                if hours[a:b].any():
                    raise ValueError(f"TOUTariff.{name}: window {window!r} overlaps another window")
                hours[a:b] = 1

    def buy_aud_per_kwh(self, dt_h: float) -> np.ndarray:
        """TOU buy price per step of one day, shape ``(24 / dt_h,)``, AUD/kWh (time-weighted
        mean where a window edge falls inside a step)."""
        minute = np.full(24 * 60, self.offpeak_aud_per_kwh)
        for (a, b) in self.shoulder_windows_h:
            minute[int(round(a * 60)):int(round(b * 60))] = self.shoulder_aud_per_kwh
        for (a, b) in self.peak_windows_h:
            minute[int(round(a * 60)):int(round(b * 60))] = self.peak_aud_per_kwh
        steps_per_day(dt_h)
        return resample_price(minute, 1.0 / 60.0, dt_h)

    def day_buy_aud_per_kwh(self, dt_h: float, sell_aud_per_kwh: np.ndarray) -> np.ndarray:
        """The day's buy price per step, AUD/kWh, shape ``(24 / dt_h,)``: the same every day
        (``sell_aud_per_kwh`` is not used)."""
        return self.buy_aud_per_kwh(dt_h)


@dataclass(frozen=True)
class SpotPassThroughTariff:
    """Dynamic retail tariff: each step's wholesale price plus a fixed network-and-retail adder.

    ``kappa^buy_t = kappa^sell_t + adder``, so the buy price follows the spot market step by step
    and is negative wherever the wholesale price is below ``-adder`` (Australian retail plans
    that pass the NEM spot price through work this way). Unlike the TOU tariff it is not known
    before the day: the embedded default gives controllers the train days' mean buy price per
    step as its forecast (``Scenario.buy_forecast_aud_per_kwh``).

    Attributes:
        adder_aud_per_kwh: charge added to the wholesale price for network, retail and market
            costs, AUD/kWh. Default 0.12 AUD/kWh, an assumption (evsafe ships no network tariff
            to derive it from); docs/calibration.md measures how the price of safety depends on it.
    """

    published_in_advance: ClassVar[bool] = False

    adder_aud_per_kwh: float = 0.12

    def __post_init__(self) -> None:
        if isinstance(self.adder_aud_per_kwh, bool) or not np.isfinite(self.adder_aud_per_kwh):
            raise ValueError(f"SpotPassThroughTariff.adder_aud_per_kwh must be a finite number of AUD/kWh, "
                             f"got {self.adder_aud_per_kwh!r}")

    def day_buy_aud_per_kwh(self, dt_h: float, sell_aud_per_kwh: np.ndarray) -> np.ndarray:
        """The day's buy price per step, AUD/kWh: ``sell_aud_per_kwh + adder`` (shape of ``sell``)."""
        sell = np.asarray(sell_aud_per_kwh, dtype=np.float64)
        if sell.shape != (steps_per_day(dt_h),):
            raise ValueError(f"SpotPassThroughTariff: sell_aud_per_kwh must have shape ({steps_per_day(dt_h)},) "
                             f"for dt_h={dt_h} h, got {sell.shape}")
        return sell + self.adder_aud_per_kwh


#: A buy tariff of the embedded default (``ScenarioSet.default(tariff=...)``, a preset's ``tariff``).
BuyTariff = TOUTariff | SpotPassThroughTariff


def wholesale_aud_per_kwh(rrp_aud_per_mwh: np.ndarray) -> np.ndarray:
    """AEMO price AUD/MWh -> AUD/kWh (divide by 1000); negative prices are kept."""
    return np.asarray(rrp_aud_per_mwh, dtype=np.float64) / 1000.0


def trade_aud_per_kwh(buy_aud_per_kwh: np.ndarray, sell_aud_per_kwh: np.ndarray) -> np.ndarray:
    """Inter-station trading price = midpoint of buy and sell (paper section V), AUD/kWh."""
    return 0.5 * (np.asarray(buy_aud_per_kwh, dtype=np.float64) + np.asarray(sell_aud_per_kwh, dtype=np.float64))
