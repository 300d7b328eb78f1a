"""EV battery parameters used when turning charging sessions into scenario EVs."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BatteryConfig:
    """Battery of every scenario EV (the paper gives no values; ACN-Data records no battery data).

    Derivation of the defaults (assumptions, not measurements):

    * ``capacity_kwh = 60``: a mid-size long-range battery-electric car of the 2020 US
      market, between the Tesla Model 3 Standard Range Plus (about 54 kWh usable) and the
      Nissan Leaf e+ / Chevrolet Bolt (62 / 66 kWh), the cars typical of a 2020 US
      workplace charging site such as Caltech's.
    * ``e_min_fraction = 0.1``, ``e_max_fraction = 0.9``: a 10-90 % state-of-charge
      window, the usual operating band kept by smart-charging studies to limit battery
      ageing; it caps one session's deliverable energy at 48 kWh. The fitting script
      ``python -m evsafe.data.fit acn`` prints the share of ACN demands above that cap
      (docs/data.md).
    * ``eta_ch = eta_dis = 0.95``: one-way AC charger + on-board charger efficiency
      of the order reported for 11-22 kW AC charging; an assumption.

    Attributes:
        capacity_kwh: battery capacity ``E^cap``, kWh (eq. 6).
        e_min_fraction: ``E^min / E^cap`` (eq. 5).
        e_max_fraction: ``E^max / E^cap`` (eq. 5).
        eta_ch: charging efficiency ``eta^ch`` (eq. 4).
        eta_dis: discharging efficiency ``eta^disch`` (eq. 4).
    """

    capacity_kwh: float = 60.0
    e_min_fraction: float = 0.1
    e_max_fraction: float = 0.9
    eta_ch: float = 0.95
    eta_dis: float = 0.95

    def __post_init__(self) -> None:
        if not (np.isfinite(self.capacity_kwh) and self.capacity_kwh > 0):
            raise ValueError(f"BatteryConfig.capacity_kwh must be > 0 kWh, got {self.capacity_kwh!r}")
        if not (0 <= self.e_min_fraction < self.e_max_fraction <= 1):
            raise ValueError(
                f"BatteryConfig: need 0 <= e_min_fraction < e_max_fraction <= 1, got "
                f"{self.e_min_fraction!r}, {self.e_max_fraction!r}"
            )
        for name in ("eta_ch", "eta_dis"):
            eta = getattr(self, name)
            if not (0 < eta <= 1):
                raise ValueError(f"BatteryConfig.{name} must lie in (0, 1], got {eta!r}")

    @property
    def e_min_kwh(self) -> float:
        return self.e_min_fraction * self.capacity_kwh

    @property
    def e_max_kwh(self) -> float:
        return self.e_max_fraction * self.capacity_kwh
