"""Scenario presets: named station layouts, base-load levels and buy tariffs of the embedded default.

A preset fixes what a planner would fix before any controller runs: where the stations sit,
how many chargers they have, who plugs in (workplace or residential sessions) and the
base-load level of the feeder, and the buy tariff. All presets use the paper's network (pandapower
``case33bw``), its 22 kW bidirectional chargers and the ACN-fitted sessions and AEMO-fitted
prices; ``paper`` and ``stressed`` its TOU tariff. docs/calibration.md measures them under exact AC
(``experiments/calibrate_presets.py``). The default is ``stressed_spot``, the one preset that meets
all four calibration targets there.

``"paper"``
    The paper's layout exactly (section V): 4 workplace stations at buses 8, 12, 22, 30 with
    5 x 22 kW V2G chargers and 13 kWp PV each. Safety barely binds on it: the stations sit on
    strong buses and the workplace sessions charge in the morning, away from the evening peak.
``"stressed"``
    The same network with the stations where a feeder is weakest: at the far ends of its two
    long branches (buses 16 and 17 of the main feeder, 31 and 32 of the lateral from bus 5), a
    workplace car park (buses 16, 31) next to a residential block (buses 17, 32) at each end,
    40 x 22 kW V2G chargers and 104 kWp PV per station (the paper's 13 kWp per 5 chargers).
    The residential stations see the workplace drivers plugging in at home after work
    (:func:`evsafe.data.session_model.residential_sessions`), in the evening peak. The 160
    chargers (one EV each) are about 5 to 10 % of the households of a 3.7 MW feeder (at 2 to
    4 kW after-diversity peak demand per household), a higher but realistic EV share. 40
    chargers per station is the smallest multiple of 10 for which uncontrolled charging
    averages at least 20 AC-violating bus-steps per train day (docs/calibration.md). Under its
    TOU tariff the perfect-foresight plan respects the limits almost for free (docs/calibration.md).
``"stressed_spot"`` (the default)
    ``stressed`` under a spot pass-through buy tariff
    (:class:`~evsafe.data.tariffs.SpotPassThroughTariff`: each step's wholesale price plus
    0.12 AUD/kWh), every other input the same. Its negative midday prices pay the plan to draw
    what the weak buses cannot carry, so respecting the limits costs the perfect-foresight plan
    a share of its cost (the price of safety, docs/calibration.md); it meets all four calibration
    targets of docs/calibration.md.

All presets use the base-load peak multiplier
:data:`~evsafe.data.simbench_profiles.DEFAULT_PEAK_LOAD_MULTIPLIER` (0.59, daily
normalisation): the highest level (in steps of 0.01) at which the network with every charger
idle has at most 0.5 AC-violating bus-steps per day on the train days (docs/calibration.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from evsafe.data.simbench_profiles import DEFAULT_PEAK_LOAD_MULTIPLIER
from evsafe.data.tariffs import BuyTariff, SpotPassThroughTariff, TOUTariff
from evsafe.grid.stations import PAPER_STATIONS, StationSpec


@dataclass(frozen=True)
class ScenarioPreset:
    """One named scenario preset.

    Attributes:
        name: the preset's name (``preset:`` in the YAML, ``--preset`` on the CLI).
        stations: station layout.
        peak_load_multiplier: base-load multiplier at each day's peak quarter-hour (daily
            normalisation, :func:`~evsafe.data.simbench_profiles.base_load_multiplier`).
        description: one line for reports.
        tariff: the buy tariff (:data:`~evsafe.data.tariffs.BuyTariff`); default the TOU tariff.
    """

    name: str
    stations: tuple[StationSpec, ...]
    peak_load_multiplier: float
    description: str
    tariff: BuyTariff = TOUTariff()


def _stressed_stations() -> tuple[StationSpec, ...]:
    def station(bus: int, profile: str) -> StationSpec:
        return StationSpec(bus=bus, n_chargers=40, charge_kw=22.0, discharge_kw=22.0, pv_kwp=104.0,
                           session_profile=profile)

    return (station(16, "workplace"), station(17, "residential"), station(31, "workplace"),
            station(32, "residential"))


#: The presets by name.
PRESETS: dict[str, ScenarioPreset] = {
    "paper": ScenarioPreset(
        "paper", PAPER_STATIONS, DEFAULT_PEAK_LOAD_MULTIPLIER,
        "the paper's layout: 4 workplace stations at buses 8, 12, 22, 30, 5 x 22 kW V2G chargers, 13 kWp PV each",
    ),
    "stressed": ScenarioPreset(
        "stressed", _stressed_stations(), DEFAULT_PEAK_LOAD_MULTIPLIER,
        "stations at the weak feeder ends: workplace at buses 16, 31 and residential at 17, 32, "
        "40 x 22 kW V2G chargers, 104 kWp PV each",
    ),
    "stressed_spot": ScenarioPreset(
        "stressed_spot", _stressed_stations(), DEFAULT_PEAK_LOAD_MULTIPLIER,
        "the stressed layout under a spot pass-through buy tariff (wholesale + 0.12 AUD/kWh)",
        SpotPassThroughTariff(adder_aud_per_kwh=0.12),
    ),
}
#: Names :func:`get_preset` accepts.
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
#: The preset of ``ScenarioSet.default()``, the env's default scenarios and ``evsafe reproduce``:
#: the one that meets the calibration targets of docs/calibration.md.
DEFAULT_PRESET = "stressed_spot"


def get_preset(name: str) -> ScenarioPreset:
    """The preset called ``name``; ``ValueError`` naming the valid ones otherwise."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {PRESET_NAMES}, got {name!r}")
    return PRESETS[name]
