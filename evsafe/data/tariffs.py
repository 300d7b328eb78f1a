"""Electricity prices seen by the charging stations (paper section V).

* buy: a retail time-of-use (TOU) tariff, AUD/kWh;
* sell: the wholesale spot price (AEMO regional reference price), AUD/kWh;
* trade: the inter-station trading price = midpoint of buy and sell.
"""

from __future__ import annotations

from dataclasses import dataclass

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


def wholesale_aud_per_kwh(rrp_aud_per_mwh: np.ndarray) -> np.ndarray:
    """AEMO price AUD/MWh -> AUD/kWh (divide by 1000); negative prices are kept."""
    return np.asarray(rrp_aud_per_mwh, dtype=np.float64) / 1000.0


def trade_aud_per_kwh(buy_aud_per_kwh: np.ndarray, sell_aud_per_kwh: np.ndarray) -> np.ndarray:
    """Inter-station trading price = midpoint of buy and sell (paper section V), AUD/kWh."""
    return 0.5 * (np.asarray(buy_aud_per_kwh, dtype=np.float64) + np.asarray(sell_aud_per_kwh, dtype=np.float64))
