"""``EVChargingGridEnv``: EV charging stations with PV and V2G on the IEEE 33-bus network.

The CMDP of section III of the paper, with the physics of section II. One episode is one
scenario day (:class:`evsafe.data.Scenario`); the agent is the DSO that sets every charger's
power and every station's trading fraction each step.

Timing and accounting conventions (the contract an LP oracle must follow to replay through
this env and reproduce its cost):

* Step ``t`` (``0 <= t < n_steps``) covers hours ``[t dt, (t + 1) dt)``. The action of step
  ``t`` holds for the whole step; it is priced at ``buy/sell/trade_aud_per_kwh[t]``, meets
  ``pv_kw[t]`` and ``base_load_multiplier[t]``, and the voltages returned in ``info`` are the
  power flow of that step.
* An EV with ``arrival_step = a`` and ``departure_step = d`` is connected in steps
  ``a <= t < d`` (``A_{i,t} = 1``); its energy is ``e_arrival_kwh`` at the start of step ``a``.
  Its eq. (12) penalty ``sigma (E^dem - E)^+`` uses the energy after step ``d - 1`` and is
  charged in the reward of step ``d - 1`` (the step at whose end it leaves). The contract has
  ``d <= n_steps``, so an EV still connected at the end of the day is assessed in the last
  step; no EV escapes assessment. The episode then ends with ``terminated=True`` (the day is
  over, nothing is left to bootstrap); ``truncated`` is always ``False``.
* Actions: ``a[:n_chargers]`` (charger order: station-major, see
  :class:`evsafe.grid.stations.ChargerLayout`) map to requested power ``a P^ch`` (``a >= 0``)
  or ``a P^disch`` (``a < 0``) in kW, so an EV never charges and discharges at once (eqs.
  1-3). The request is projected onto the feasible interval of eqs. (1)-(5) (0 kW where no EV
  is connected; energy kept in ``[E^min, E^max]``); ``info["clipped_kw"]`` reports
  ``sum |requested - applied|``. ``a[n_chargers:]`` are the stations' trading actions, mapped
  to fractions ``f = (a + 1) / 2`` in ``[0, 1]`` (values outside ``[-1, 1]`` are clipped and the
  excess reported in ``info["trade_action_clipped"]``); matching rule in
  :func:`evsafe.envs.physics.match_trades_kw`.
* Station balance: ``net_kw = sum(charger kW) - pv_kw`` (PV is always used, never
  curtailed); after trading, the residual deficit is bought at the buy price and the residual
  surplus sold at the sell price (even when the sell price is negative).
* Reward = ``-(energy_cost + degradation_cost + unmet_penalty)``, the step's terms of eq. (13),
  in AUD. Trade payments cancel between stations and are not in the reward (they are in
  ``info["station_cost_aud"]``).
* Safety cost ``info["cost"] = beta VVN + (1 - beta) VVA`` (eqs. 14-16) over all buses, from the
  voltages of this step's power flow.
* Network (``config.network``, case33bw by default; docs/networks.md): bus consumption = the
  network's nominal load (P and Q) x ``base_load_multiplier[t]`` (``config.base_load``
  ``"mix"``; on the SimBench nets by default each load's own profile, ``"network"``)
  plus each station's ``net_kw`` on its bus at unity power factor (EVs and PV draw no
  reactive power). Trading does not change any bus injection.

Observation (float32, shape ``(3 n_chargers + n_stations + 2 + n_bus + 1,)``, in this order;
slices in :attr:`EVChargingGridEnv.obs_slices`):

1. per charger ``i`` (``3 i .. 3 i + 2``): connected ``A_{i,t}`` (0/1); remaining demand
   ``E^r = (E^dem - E)^+ / E^cap`` (fraction of the battery, 0 when empty); remaining time
   ``T^r = (d - t) / n_steps`` (fraction of the day, 0 when empty);
2. per station: ``pv_kw[t] / pv_kwp`` (0 for a station without PV);
3. buy price, sell price at step t, AUD/kWh divided by ``price_scale_aud_per_kwh``;
4. per bus: ``(v - (V_upper + V_lower)/2) / ((V_upper - V_lower)/2)`` (-1 at V_lower, +1 at
   V_upper) for the voltages after the previous step's power flow; at ``reset`` the power
   flow of step 0 with every charger idle;
5. time of day ``t / n_steps``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from evsafe.data.base_load import BASE_LOADS, base_load_kw, resolve_base_load
from evsafe.data.presets import DEFAULT_PRESET, PRESET_NAMES, get_preset
from evsafe.data.scenario import DEFAULT_DT_H, Scenario
from evsafe.data.scenario_set import ScenarioSet  # lazy: the data layer builds on demand
from evsafe.envs import physics
from evsafe.envs.schedule import ChargerSchedule, build_charger_schedule
from evsafe.grid.network import RadialNetwork, check_network_name, load_network
from evsafe.grid.placement import StationRule, place_buses
from evsafe.grid.stations import ChargerLayout, StationSpec
from evsafe.grid.voltage import VOLTAGE_MODELS, VoltageModel, make_voltage_model

#: Charger action mappings (``EVChargingGridConfig.action_mode``).
ACTION_MODES: tuple[str, ...] = ("power", "deadline", "deadline_g2v", "deadline_store")
#: Who gets one charger action (``EVChargingGridConfig.action_granularity``).
ACTION_GRANULARITIES: tuple[str, ...] = ("charger", "station", "fleet")
#: Who sets the stations' trading fractions (``EVChargingGridConfig.trading``).
TRADING_MODES: tuple[str, ...] = ("agent", "greedy")
#: Observation layouts (``EVChargingGridConfig.observation``).
OBSERVATIONS: tuple[str, ...] = ("paper", "extended")
#: Hours ahead at which the ``"extended"`` observation shows the buy price known in advance
#: (``Scenario.buy_ahead_aud_per_kwh``: the TOU tariff, or a spot tariff's forecast): every
#: hour for the next 8 hours; past the end of the day the last step's price is repeated.
TOU_LOOKAHEAD_H: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0)


@dataclass(frozen=True)
class EVChargingGridConfig:
    """Configuration of :class:`EVChargingGridEnv` (every field can be passed to
    ``gymnasium.make("evsafe/EVChargingGrid-v0", **fields)``).

    Attributes:
        stations: station layout; ``None`` = the scenario set's layout (the ``preset``'s for the
            embedded default). Dicts are accepted and turned into :class:`StationSpec`. A
            mapping with ``n_stations`` (or a :class:`evsafe.grid.placement.StationRule`) is a
            rule, placed on ``network`` here (docs/networks.md). On a network other than
            case33bw, ``None`` = the preset's stations re-placed by the ``spread`` rule.
        network: the distribution network, a name of :data:`evsafe.grid.network.NETWORK_NAMES`
            (``"case33bw"``, ``"1-MV-semiurb--0-sw"``, ``"1-MV-rural--0-sw"``, ``"mv_oberrhein"``);
            docs/networks.md. A ``network=`` object passed to the env takes precedence.
        voltage_model: ``"lindistflow"`` (eq. 11), ``"ac"`` (lightsim2grid) or ``"pandapower"``.
        v_lower: lower voltage limit ``V_lower``, p.u.
        v_upper: upper voltage limit ``V_upper``, p.u.
        beta: VVN / VVA trade-off weight of eq. (16), in ``[0, 1]``.
        sigma: unmet-demand penalty coefficient of eq. (12), AUD/kWh. Default 3.0 AUD/kWh (the
            paper gives no value), about 9x the default TOU peak rate (0.3403 AUD/kWh,
            :class:`evsafe.data.tariffs.TOUTariff`): delivering the demand is always cheaper
            than the penalty at retail prices, and large enough for the learners to learn from
            the sparse departure penalty (docs/tuning.md, "Why sigma is 3.0 AUD per kWh").
        kappa_batt: battery price ``kappa^batt`` of eq. (13), AUD per battery. Default 12,000
            AUD, an assumption: a 60 kWh pack (the default EV battery,
            :class:`evsafe.data.battery.BatteryConfig`) at about 200 AUD/kWh (BloombergNEF's
            2023 average pack price, 139 USD/kWh, at about 0.66 USD/AUD), rounded down.
        cycle_life: ``L^cyc`` of eq. (6), full equivalent cycles; default 3,000 (assumed,
            typical Li-ion EV cycle life). With the defaults, eq. (6) costs
            0.5 x 12,000 / (60 x 3,000) = 0.033 AUD per kWh of battery throughput.
        scenario_seed: seed of the scenario set (day generation and train/test split).
        preset: scenario preset of the embedded default / file scenario set
            (:data:`evsafe.data.presets.PRESET_NAMES`; default ``"stressed_spot"``, the one that
            meets the calibration targets of docs/calibration.md); its station layout is the env's when neither
            ``stations`` nor a scenario set gives one.
        dt_h: step length for the default / file scenario set, hours (default
            :data:`evsafe.data.DEFAULT_DT_H`, 0.25 h).
        sessions_path, prices_path, solar_path: data files for ``ScenarioSet.from_files``;
            all ``None`` = the embedded default ``ScenarioSet.default``.
        n_days, test_fraction: passed to the scenario-set builder when not ``None``.
        price_scale_aud_per_kwh: observation scale for prices, AUD/kWh (> 0).
        ac_tol_pu: Newton-Raphson tolerance of the ``"ac"`` model, p.u. power mismatch.
        action_mode: how charger actions become powers. ``"power"`` (the paper's): ``a P^ch``
            / ``a P^disch`` projected onto the feasible interval; ``"deadline"``: the
            deadline-feasible mapping of :func:`evsafe.envs.physics.deadline_power_kw`
            (``-1`` most V2G that keeps the target reachable, ``0`` least charging that
            still reaches it, ``+1`` fastest charging to the target), under which no action
            sequence leaves reachable demand unmet. ``"deadline_g2v"``: the same without V2G,
            ``[-1, 1]`` mapped linearly onto ``[p_must, fastest charging to the target]``.
            ``"deadline_store"`` (:func:`evsafe.envs.physics.deadline_store_power_kw`): ``-1``
            most V2G that keeps the target reachable, ``-0.5`` ``p_must``, ``0`` fastest
            charging to the target, ``+1`` full power up to ``E^max`` (storage above the
            target, to give back later); single envs only (not :class:`BatchedEVChargingGrid`).
        action_granularity: ``"charger"`` (the paper's: one action per charger) or
            ``"station"``: one charger action per station, applied to each of its chargers
            through ``action_mode`` (with ``"deadline"`` every EV still gets its own power from
            its own deadline and energy); ``"fleet"``: one charger action for every charger.
        trading: ``"agent"`` (the paper's: one trading action per station) or ``"greedy"``:
            every station offers its whole surplus / bids its whole deficit (``f = 1``) when the
            buy price is at least the sell price, else nothing (``f = 0``), the rule of
            ``rule_based``; the trading actions then leave the action space. Matching a
            surplus with a deficit saves ``buy - sell`` per kWh, so ``f = 1`` is optimal
            whenever ``buy >= sell`` and trading only loses otherwise.
        observation: ``"paper"`` (the observation of section III, listed in the module
            docstring) or ``"extended"``: the paper's entries followed by per-charger laxity,
            V2G headroom and price advantage, and the buy price of the next hours known in
            advance (see :data:`TOU_LOOKAHEAD_H`). Both look-aheads read future steps from
            ``Scenario.buy_ahead_aud_per_kwh`` (the TOU tariff itself; for a spot tariff its
            forecast, so the observation never shows a future spot price).
        base_load: where each bus's base load comes from (:data:`evsafe.data.base_load.BASE_LOADS`,
            docs/networks.md): ``"mix"``: the network's nominal load x the scenario's
            ``base_load_multiplier[t]`` (the SimBench household/commercial mix on every bus);
            ``"network"``: each load's own SimBench load profile (its ``profile`` column) on the
            scenario's SimBench day, at the mix's level (:func:`evsafe.data.base_load.base_load_kw`);
            ``"auto"`` (default): ``"network"`` on the SimBench nets (every load names a profile),
            ``"mix"`` on the others (case33bw, mv_oberrhein). The env's resolved choice is
            :attr:`EVChargingGridEnv.base_load`.
    """

    stations: tuple[StationSpec, ...] | None = None
    network: str = "case33bw"
    voltage_model: str = "lindistflow"
    v_lower: float = 0.95
    v_upper: float = 1.05
    beta: float = 0.5
    sigma: float = 3.0
    kappa_batt: float = 12_000.0
    cycle_life: float = 3_000.0
    scenario_seed: int = 0
    preset: str = DEFAULT_PRESET
    dt_h: float = DEFAULT_DT_H
    sessions_path: str | None = None
    prices_path: str | None = None
    solar_path: str | None = None
    n_days: int | None = None
    test_fraction: float | None = None
    price_scale_aud_per_kwh: float = 1.0
    ac_tol_pu: float = 1e-10
    action_mode: str = "power"
    action_granularity: str = "charger"
    trading: str = "agent"
    observation: str = "paper"
    base_load: str = "auto"

    def __post_init__(self) -> None:
        check_network_name(self.network, field="EVChargingGridConfig.network")
        rule = self.stations
        if isinstance(rule, dict) and "bus" not in rule:
            rule = StationRule.from_mapping(rule)
        if rule is None and self.network != "case33bw" and self.preset in PRESET_NAMES:
            specs = get_preset(self.preset).stations
            rule = tuple(StationSpec(**{**dataclasses.asdict(st), "bus": int(b)}) for st, b in zip(
                specs, _place(load_network(self.network), len(specs)), strict=True))
        if isinstance(rule, StationRule):
            rule = rule.place(load_network(self.network))
        object.__setattr__(self, "stations", rule)
        if self.stations is not None:
            stations = tuple(StationSpec(**s) if isinstance(s, dict) else s for s in self.stations)
            if not stations:
                raise ValueError("EVChargingGridConfig.stations must not be empty")
            for k, s in enumerate(stations):
                if not isinstance(s, StationSpec):
                    raise ValueError(f"EVChargingGridConfig.stations[{k}] must be a StationSpec, got {s!r}")
            object.__setattr__(self, "stations", stations)
        if self.preset not in PRESET_NAMES:
            raise ValueError(f"EVChargingGridConfig.preset must be one of {PRESET_NAMES}, got {self.preset!r}")
        if self.voltage_model not in VOLTAGE_MODELS:
            raise ValueError(
                f"EVChargingGridConfig.voltage_model must be one of {VOLTAGE_MODELS}, got {self.voltage_model!r}"
            )
        if self.action_mode not in ACTION_MODES:
            raise ValueError(
                f"EVChargingGridConfig.action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}"
            )
        if self.action_granularity not in ACTION_GRANULARITIES:
            raise ValueError(
                f"EVChargingGridConfig.action_granularity must be one of {ACTION_GRANULARITIES}, "
                f"got {self.action_granularity!r}"
            )
        if self.trading not in TRADING_MODES:
            raise ValueError(f"EVChargingGridConfig.trading must be one of {TRADING_MODES}, got {self.trading!r}")
        if not isinstance(self.base_load, str) or self.base_load not in BASE_LOADS:
            raise ValueError(f"EVChargingGridConfig.base_load must be one of {BASE_LOADS}, got {self.base_load!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(
                f"EVChargingGridConfig.observation must be one of {OBSERVATIONS}, got {self.observation!r}"
            )
        for name in ("v_lower", "v_upper", "beta", "sigma", "kappa_batt", "cycle_life", "dt_h",
                     "price_scale_aud_per_kwh", "ac_tol_pu"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"EVChargingGridConfig.{name} must be a finite number, got {value!r}")
        if not 0.0 < self.v_lower < self.v_upper:
            raise ValueError(
                f"EVChargingGridConfig.v_lower must satisfy 0 < v_lower < v_upper, got "
                f"v_lower={self.v_lower!r}, v_upper={self.v_upper!r}"
            )
        if not 0.0 <= self.beta <= 1.0:
            raise ValueError(f"EVChargingGridConfig.beta must lie in [0, 1], got {self.beta!r}")
        for name in ("sigma", "kappa_batt"):
            if getattr(self, name) < 0:
                raise ValueError(f"EVChargingGridConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("cycle_life", "dt_h", "price_scale_aud_per_kwh", "ac_tol_pu"):
            if getattr(self, name) <= 0:
                raise ValueError(f"EVChargingGridConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if isinstance(self.scenario_seed, bool) or not isinstance(self.scenario_seed, (int, np.integer)):
            raise ValueError(f"EVChargingGridConfig.scenario_seed must be an int, got {self.scenario_seed!r}")

    def replace(self, **changes: Any) -> EVChargingGridConfig:
        """A copy with ``changes`` applied; unknown names raise ``ValueError`` naming them."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"EVChargingGridConfig has no field(s) {unknown}; known: {sorted(known)}")
        return dataclasses.replace(self, **changes)


def _place(network: RadialNetwork, n: int) -> np.ndarray:
    return place_buses(network, n, "spread")


class _ScenarioList:
    """Train = test = the given scenarios (used when a plain ``Scenario`` or sequence is passed)."""

    def __init__(self, scenarios: Sequence[Scenario]) -> None:
        self._days = tuple(scenarios)
        self.stations = None
        self.source = "user scenarios"

    def days(self, split: str) -> tuple[Scenario, ...]:
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        return self._days


def _default_scenarios(config: EVChargingGridConfig, stations: tuple[StationSpec, ...]):
    extra = {} if config.test_fraction is None else {"test_fraction": config.test_fraction}
    paths = (config.sessions_path, config.prices_path, config.solar_path)
    if any(p is not None for p in paths):
        if config.n_days is not None:
            raise ValueError("EVChargingGridConfig.n_days applies to the embedded default only, not to data files")
        return ScenarioSet.from_files(
            sessions=config.sessions_path, prices=config.prices_path, solar=config.solar_path,
            seed=config.scenario_seed, stations=stations, dt_h=config.dt_h, preset=config.preset, **extra,
        )
    if config.n_days is not None:
        extra["n_days"] = config.n_days
    return ScenarioSet.default(seed=config.scenario_seed, stations=stations, dt_h=config.dt_h,
                               preset=config.preset, **extra)


class ChargerRequest(NamedTuple):
    """What the action mapping of :meth:`EVChargingGridEnv.charger_request` gives one step's action.

    Attributes:
        p_kw: charger power the mapping gives, kW (+ charge / - discharge), ``(n_chargers,)``,
            within ``[lower_kw, upper_kw]``.
        lower_kw, upper_kw: the feasible interval of eqs. (1)-(5) per charger, kW
            (:func:`~evsafe.envs.physics.feasible_power_bounds_kw`).
        p_must_kw: the deadline modes' ``p_must`` (least charging that still reaches the target), kW,
            ``(n_chargers,)``; ``None`` in ``"power"`` mode (:meth:`EVChargingGridEnv.deadline_floor_kw`).
        clipped_kw: per charger, the request the env removed (``info["clipped_kw_per_charger"]``), kW.
        deadline_shift_kw: ``info["deadline_shift_kw"]``, kW.
        trade_action: the stations' trading actions (greedy ones filled in), ``(n_stations,)``.
        action_abs_max: ``max |action|`` (above 1: the trading fractions get clipped).
    """

    p_kw: np.ndarray
    lower_kw: np.ndarray
    upper_kw: np.ndarray
    p_must_kw: np.ndarray | None
    clipped_kw: np.ndarray
    deadline_shift_kw: float
    trade_action: np.ndarray
    action_abs_max: float


#: Observation bounds (see ``EVChargingGridEnv.observation_space``): PV per unit of kWp, and
#: |price| in AUD/kWh. A day outside them is rejected at ``reset`` with a ValueError.
OBS_PV_BOUND = 10.0
OBS_PRICE_BOUND_AUD_PER_KWH = 1000.0


def generator_from_state(state: dict[str, Any]) -> np.random.Generator:
    """A numpy ``Generator`` in the state ``state`` (``generator.bit_generator.state`` of one, any
    bit generator numpy has): how a checkpoint puts an env's day draws back."""
    bit_generator = getattr(np.random, state["bit_generator"])()
    bit_generator.state = state
    return np.random.Generator(bit_generator)


def choose_day(scenarios: Any, options: dict[str, Any] | None, rng: np.random.Generator) -> tuple[str, int]:
    """The ``(split, day index)`` a reset starts: ``options`` ``{"split": "train" | "test", "day":
    i}``; without ``"day"`` a day of the split drawn with ``rng``. Shared by
    :class:`EVChargingGridEnv` and :class:`~evsafe.envs.BatchedEVChargingGrid`.

    Raises:
        ValueError: an unknown option key, or a day that is not an int index of the split.
    """
    options = dict(options or {})
    unknown = set(options) - {"split", "day"}
    if unknown:
        raise ValueError(f"reset options: unknown keys {sorted(unknown)} (known: 'split', 'day')")
    split = options.get("split", "train")
    days = scenarios.days(split)
    if "day" not in options:
        return split, int(rng.integers(len(days)))
    day = options["day"]
    if isinstance(day, bool) or not isinstance(day, (int, np.integer)) or not 0 <= day < len(days):
        raise ValueError(f"reset options: day must be an int in [0, {len(days)}) for split {split!r}, got {day!r}")
    return split, int(day)


class EVChargingGridEnv(gym.Env):
    """EV charging stations on the IEEE 33-bus network (see the module docstring for the
    observation, action, reward, cost and the timing conventions).

    Args:
        config: the configuration; fields can also be given as keyword arguments, which
            override ``config``'s.
        scenarios: a ``ScenarioSet`` (anything with ``days(split)`` and ``stations``), a single
            :class:`Scenario`, or a sequence of them (then train = test = that list). ``None``:
            ``ScenarioSet.default(seed=config.scenario_seed)`` (or ``from_files`` when paths are set).
        network: the radial network; ``None``: the config's ``network`` (a name here sets that field).
        render_mode: unused (no rendering); only ``None`` is accepted.
        **kwargs: :class:`EVChargingGridConfig` fields.

    Raises:
        ValueError: a bad config field (named), a station bus not in the network, stations that
            differ from the scenario set's, or scenarios that do not fit the stations.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        config: EVChargingGridConfig | None = None,
        scenarios: Any = None,
        network: RadialNetwork | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__()
        if render_mode is not None:
            raise ValueError(f"render_mode: EVChargingGridEnv does not render, got {render_mode!r}")
        if isinstance(network, str):  # a network name is the config field (gymnasium.make(..., network=NAME))
            kwargs["network"], network = network, None
        config = (config or EVChargingGridConfig()).replace(**kwargs) if kwargs else (config or EVChargingGridConfig())
        self.config = config
        if network is None:
            network = load_network(config.network)
        self.network = network

        if isinstance(scenarios, Scenario):
            scenarios = _ScenarioList([scenarios])
        elif isinstance(scenarios, (list, tuple)):
            if not scenarios or not all(isinstance(s, Scenario) for s in scenarios):
                raise ValueError("scenarios: a sequence must be a non-empty list of Scenario")
            scenarios = _ScenarioList(scenarios)
        set_stations = getattr(scenarios, "stations", None) if scenarios is not None else None
        if config.stations is not None:
            stations = config.stations
            if set_stations is not None and tuple(set_stations) != stations:
                raise ValueError(
                    f"EVChargingGridConfig.stations {stations} differ from the scenario set's "
                    f"stations {tuple(set_stations)}"
                )
        elif set_stations is not None:
            stations = tuple(set_stations)
        else:
            stations = get_preset(config.preset).stations
        self.network.check_station_buses(stations, field="EVChargingGridConfig.stations")
        #: ``"mix"`` or ``"network"``: ``config.base_load`` resolved on the network (docs/networks.md)
        self.base_load = resolve_base_load(self.network, config.base_load, field="EVChargingGridConfig.base_load")
        self.stations: tuple[StationSpec, ...] = stations
        self.scenarios = scenarios if scenarios is not None else _default_scenarios(config, stations)
        for split in ("train", "test"):
            if not self.scenarios.days(split):
                raise ValueError(f"scenarios: the {split!r} split has no days")

        self.voltage_model: VoltageModel = make_voltage_model(
            config.voltage_model, self.network, **({"tol_pu": config.ac_tol_pu} if config.voltage_model == "ac" else {})
        )

        # --- constant per-charger / per-station arrays (allocated once) ---------------------
        #: the stations' layout per charger (station, offsets, P^ch, P^disch, bus)
        self.layout = charger_layout = ChargerLayout.from_stations(stations)
        self.n_stations = charger_layout.n_stations
        self.n_chargers = charger_layout.n_chargers
        self.n_bus = self.network.n_bus
        self.charger_station = charger_layout.station
        self.charger_offsets = charger_layout.offsets
        self._charge_kw = charger_layout.charge_kw
        self._discharge_kw = charger_layout.discharge_kw
        self._pv_kwp = np.array([s.pv_kwp for s in stations], dtype=float)
        self._pv_inv = np.divide(1.0, self._pv_kwp, out=np.zeros_like(self._pv_kwp), where=self._pv_kwp > 0)
        # station -> charger summation and bus <- station placement matrices
        self._station_of_charger = charger_layout.station_sum_matrix()
        self._bus_of_station = charger_layout.bus_placement_matrix(self.n_bus)
        self._v_mid = 0.5 * (config.v_upper + config.v_lower)
        self._v_half_inv = 2.0 / (config.v_upper - config.v_lower)

        # --- spaces -------------------------------------------------------------------------
        n_ch, n_st, n_bus = self.n_chargers, self.n_stations, self.n_bus
        self.obs_slices: dict[str, slice] = {}
        pos = 0
        layout = [("chargers", 3 * n_ch), ("pv", n_st), ("prices", 2), ("voltages", n_bus), ("time", 1)]
        if config.observation == "extended":
            layout += [("chargers_extended", 3 * n_ch), ("tou_ahead", len(TOU_LOOKAHEAD_H))]
        for name, size in layout:
            self.obs_slices[name] = slice(pos, pos + size)
            pos += size
        # finite bounds that hold for every admissible day (checked in reset, never clipped):
        # PV up to 10x the station's kWp, |price| up to OBS_PRICE_BOUND_AUD_PER_KWH (the AEMO
        # market price cap is 17.5 AUD/kWh), voltages in [0, 2] p.u.
        sl = self.obs_slices
        low = np.zeros(pos, dtype=np.float32)
        high = np.ones(pos, dtype=np.float32)
        high[sl["pv"]] = OBS_PV_BOUND
        price_bound = OBS_PRICE_BOUND_AUD_PER_KWH / config.price_scale_aud_per_kwh
        low[sl["prices"]], high[sl["prices"]] = -price_bound, price_bound
        low[sl["voltages"]] = (0.0 - self._v_mid) * self._v_half_inv
        high[sl["voltages"]] = (2.0 - self._v_mid) * self._v_half_inv
        if config.observation == "extended":
            ext = sl["chargers_extended"]
            low[ext.start:ext.stop:3] = -1.0  # laxity, clipped to [-1, 1]
            high[ext.start + 2:ext.stop:3] = 2.0 * price_bound  # price advantage >= 0
            low[sl["tou_ahead"]], high[sl["tou_ahead"]] = -price_bound, price_bound
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        #: number of charger actions: one per charger, or one per station (``action_granularity``)
        self.n_charger_actions = {"charger": n_ch, "station": n_st, "fleet": 1}[config.action_granularity]
        #: number of trading actions: one per station, or none (``trading="greedy"``)
        self.n_trade_actions = n_st if config.trading == "agent" else 0
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n_charger_actions + self.n_trade_actions,),
                                       dtype=np.float32)
        self._obs = np.zeros(pos, dtype=np.float32)
        self._obs_er = slice(sl["chargers"].start + 1, sl["chargers"].stop, 3)  # E^r entries
        self._obs_v = sl["voltages"]
        if config.observation == "extended":
            ext = sl["chargers_extended"]
            self._obs_laxity = slice(ext.start, ext.stop, 3)
            self._obs_headroom = slice(ext.start + 1, ext.stop, 3)

        # episode state (set by reset)
        self.scenario: Scenario | None = None
        self.schedule: ChargerSchedule | None = None
        self.split = "train"
        self.day_index = -1
        self.t = 0
        self.energy_kwh = np.zeros(n_ch)
        self.voltages_pu = np.full(n_bus, self.network.v0_pu)
        #: ``(station_net_kw, step)`` of the power flow that gave :attr:`voltages_pu` (the previous
        #: step's, or step 0 with every charger idle after ``reset``); ``None`` before the first reset
        self.last_flow: tuple[np.ndarray, int] | None = None
        #: optional hook ``power_filter(env, request) -> (p_kw, info)`` applied in :meth:`step` to the
        #: mapped charger powers (a :class:`ChargerRequest`) before they act; set by
        #: :class:`evsafe.safety.SafetyFilter`. ``None``: the env's own CMDP.
        self.power_filter = None

    # ------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start a day. ``options``: ``{"split": "train" | "test", "day": i}``; without ``"day"``
        a day of the split is drawn with the env's RNG (``np_random``)."""
        super().reset(seed=seed)
        split, day = choose_day(self.scenarios, options, self.np_random)
        scenario = self.scenarios.days(split)[day]
        self._load_day(scenario)
        self.split, self.day_index = split, day
        self.voltage_model.reset()
        # voltages "after the previous step" at the start: step 0 with every charger idle
        self.voltages_pu = self._power_flow(-self._pv[0], 0)
        self.last_flow = (-self._pv[0], 0)
        return self._observation(), {"day": scenario.name, "day_index": day, "split": split,
                                     "voltages": self.voltages_pu.copy()}

    def _load_day(self, scenario: Scenario) -> None:
        if scenario.n_stations != self.n_stations:
            raise ValueError(
                f"Scenario {scenario.name!r} has {scenario.n_stations} stations, the env has {self.n_stations}"
            )
        for name in ("buy_aud_per_kwh", "sell_aud_per_kwh"):
            if np.abs(getattr(scenario, name)).max() > OBS_PRICE_BOUND_AUD_PER_KWH:
                raise ValueError(
                    f"Scenario {scenario.name!r}: {name} exceeds the observation bound of "
                    f"{OBS_PRICE_BOUND_AUD_PER_KWH} AUD/kWh in magnitude"
                )
        if np.any(scenario.pv_kw * self._pv_inv > OBS_PV_BOUND) or np.any(scenario.pv_kw[:, self._pv_kwp == 0] > 0):
            raise ValueError(
                f"Scenario {scenario.name!r}: pv_kw exceeds {OBS_PV_BOUND} x the station's pv_kwp "
                f"(or a station with pv_kwp = 0 has PV)"
            )
        self.scenario = scenario
        self.schedule = build_charger_schedule(scenario, self.stations)
        self.dt_h = float(scenario.dt_h)
        self.n_steps = scenario.n_steps
        self._inv_n_steps = 1.0 / self.n_steps
        self._buy = scenario.buy_aud_per_kwh
        self._buy_ahead = scenario.buy_ahead_aud_per_kwh  # what is known of future buy prices
        self._sell = scenario.sell_aud_per_kwh
        self._trade = scenario.trade_aud_per_kwh
        self._pv = scenario.pv_kw
        #: per-bus base load of every step of the day, kW / kvar, ``(n_steps, n_bus)`` (read-only)
        self._base_p_t, self._base_q_t = base_load_kw(self.network, scenario, self.base_load)
        self._base_p_t.setflags(write=False)
        self._base_q_t.setflags(write=False)
        self.t = 0
        sch = self.schedule
        self.energy_kwh = np.where(sch.arriving[0], sch.e_arrival_kwh[0], 0.0)
        self._build_static_observations()

    def bus_injections(self, station_net_kw: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Net consumption per bus at step ``t`` of the loaded day for the stations' net power
        ``station_net_kw`` (kW, shape ``(n_stations,)``): ``(p_kw, q_kvar)``, each ``(n_bus,)``;
        the step's base load (``base_load``: nominal x ``base_load_multiplier[t]``, or each load's
        own profile) plus each station's net power on its bus at unity power factor. Every voltage
        model, the oracle's AC replay and the evaluation's LinDistFlow column read the grid through
        this one function (``q_kvar`` is a read-only view)."""
        return self._base_p_t[t] + self._bus_of_station @ station_net_kw, self._base_q_t[t]

    def _power_flow(self, station_net_kw: np.ndarray, t: int) -> np.ndarray:
        """Bus voltages, p.u., for the stations' net power at step ``t`` (plus the step's base load)."""
        return self.voltage_model.voltages(*self.bus_injections(station_net_kw, t))

    def _build_static_observations(self) -> None:
        """Every observation entry that does not depend on the agent, for each step of the day
        (row ``n_steps`` is the terminal observation: no EV, last step's PV and prices)."""
        sch, n, sl = self.schedule, self.n_steps, self.obs_slices
        static = np.zeros((n + 1, self._obs.shape[0]), dtype=np.float64)
        te = np.minimum(np.arange(n + 1), n - 1)
        chargers = static[:, sl["chargers"]].reshape(n + 1, self.n_chargers, 3)
        chargers[:, :, 0] = sch.connected
        chargers[:, :, 2] = (sch.departure_step - np.arange(n + 1)[:, None]) / n
        static[:, sl["pv"]] = self._pv[te] * self._pv_inv
        scale = 1.0 / self.config.price_scale_aud_per_kwh
        static[:, sl["prices"].start] = self._buy[te] * scale
        static[:, sl["prices"].start + 1] = self._sell[te] * scale
        static[:, sl["time"].start] = np.arange(n + 1) / n
        if self.config.observation == "extended":
            # price advantage: buy price now minus the cheapest buy price before the EV leaves
            # (now: observed; later steps: as known in advance)
            steps = np.arange(n + 1)
            window_min = np.full((n + 1, n + 1), np.inf)  # window_min[t, d] = min(buy[t], ahead[t+1:d])
            for t in range(n):
                window_min[t, t + 1] = self._buy[t]
                window_min[t, t + 2:] = np.minimum(self._buy[t], np.minimum.accumulate(self._buy_ahead[t + 1:]))
            dep = np.maximum(sch.departure_step.astype(np.int64), steps[:, None] + 1).clip(max=n)
            cheapest = window_min[steps[:, None], dep]
            advantage = np.where(sch.connected > 0, self._buy[te][:, None] - cheapest, 0.0)
            static[:, sl["chargers_extended"].start + 2:sl["chargers_extended"].stop:3] = advantage * scale
            ahead = [np.minimum(np.arange(n + 1) + max(int(round(h / self.dt_h)), 1), n - 1) for h in TOU_LOOKAHEAD_H]
            static[:, sl["tou_ahead"]] = np.stack([self._buy_ahead[k] for k in ahead], axis=1) * scale
            # laxity: steps left minus steps of full-power charging still needed, per day length
            self._steps_left = (sch.departure_step - steps[:, None]) * sch.connected
            self._inv_full_step_kwh = sch.connected / (self._charge_kw * sch.eta_ch * self.dt_h)
        self._static_obs = static.astype(np.float32)
        # E^r / E^cap = (E^dem - E)^+ / E^cap for connected EVs: per-step target and 1 / capacity
        self._target_kwh = sch.e_target_kwh
        self._inv_capacity = sch.connected / sch.capacity_kwh

    def _observation(self) -> np.ndarray:
        t = self.t
        obs = self._static_obs[t].copy()
        obs[self._obs_er] = np.maximum(self._target_kwh[t] - self.energy_kwh, 0.0) * self._inv_capacity[t]
        obs[self._obs_v] = (self.voltages_pu - self._v_mid) * self._v_half_inv
        if self.config.observation == "extended":
            gap = self._target_kwh[t] - self.energy_kwh
            obs[self._obs_laxity] = physics.laxity(self._steps_left[t], gap, self._inv_full_step_kwh[t],
                                                   self._inv_n_steps)
            obs[self._obs_headroom] = np.maximum(-gap, 0.0) * self._inv_capacity[t]
        return obs

    # ------------------------------------------------------------------------------------------
    def charger_request(self, action: np.ndarray) -> ChargerRequest:
        """The charger powers the action mapping gives ``action`` at the current step, without
        stepping (the first half of :meth:`step`; the safety filter and deployment code use it).

        Raises:
            RuntimeError: called before ``reset`` or after the day ended.
            ValueError: an action of the wrong shape or with non-finite entries.
        """
        if self.schedule is None:
            raise RuntimeError("EVChargingGridEnv.step called before reset")
        if self.t >= self.n_steps:
            raise RuntimeError("EVChargingGridEnv.step called after the day ended; call reset")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        n_ca, n_ta = self.n_charger_actions, self.n_trade_actions
        if a.shape[0] != n_ca + n_ta:
            raise ValueError(
                f"action must have {n_ca + n_ta} entries ({n_ca} charger actions "
                f"({self.config.action_granularity} granularity) + {n_ta} trading actions), "
                f"got shape {np.shape(action)}"
            )
        a_abs_max = float(np.abs(a).max())  # NaN / inf propagate into the max
        if not math.isfinite(a_abs_max):
            raise ValueError(f"action contains non-finite values at indices {np.flatnonzero(~np.isfinite(a)).tolist()}")
        cfg, sch, t, dt = self.config, self.schedule, self.t, self.dt_h
        a_ch, a_tr = a[:n_ca], a[n_ca:]
        if cfg.action_granularity == "station":  # one action per station, for each of its chargers
            a_ch = a_ch[self.charger_station]
        elif cfg.action_granularity == "fleet":  # one action for every charger
            a_ch = np.full(self.n_chargers, a_ch[0])
        if n_ta == 0:  # greedy trading: f = 1 when buy >= sell, else 0
            a_tr = np.full(self.n_stations, physics.greedy_trade_action(self._buy[t], self._sell[t]))
        e = self.energy_kwh
        eta_ch, eta_dis = sch.eta_ch[t], sch.eta_dis[t]

        # eqs. (1)-(3): one signed action per charger -> charge or discharge, never both
        p_req = physics.action_to_power_kw(a_ch, self._charge_kw, self._discharge_kw)
        # eqs. (1), (2), (5): project onto what the connected EV can take this step
        lower, upper = physics.feasible_power_bounds_kw(
            e, sch.e_min_kwh[t], sch.e_max_kwh[t], eta_ch, eta_dis, sch.connected[t],
            self._charge_kw, self._discharge_kw, dt,
        )
        p_kw, clipped_kw = physics.project_power_kw(p_req, lower, upper)
        deadline_shift_kw = 0.0
        p_must = None
        if cfg.action_mode != "power":
            p_power_mode = p_kw
            a_dl = np.clip(a_ch, -1.0, 1.0)
            if cfg.action_mode == "deadline_g2v":  # [-1, 1] -> the charging half [0, 1]
                a_dl = 0.5 * (a_dl + 1.0)
            mapping = physics.deadline_store_power_kw if cfg.action_mode == "deadline_store" else physics.deadline_power_kw
            p_kw, p_must = mapping(
                a_dl, e, sch.e_target_kwh[t], np.maximum(sch.departure_step[t] - t, 1),
                lower, upper, self._charge_kw, eta_ch, eta_dis, dt,
            )
            # the mapping is feasible by construction: what it changed against the paper's
            # mapping of the same action is reported instead of a projection
            deadline_shift_kw = float(np.abs(p_kw - p_power_mode).sum())
            clipped_kw = physics.excess_action_power_kw(a_ch, self._charge_kw, self._discharge_kw)
        return ChargerRequest(p_kw, lower, upper, p_must, clipped_kw, deadline_shift_kw, a_tr, a_abs_max)

    def deadline_floor_kw(self) -> np.ndarray:
        """``p_must`` of every charger at the current step, kW, ``(n_chargers,)``: the least charging
        power that still lets its EV reach its target by charging at full power afterwards (the
        ``a = 0`` anchor of :func:`evsafe.envs.physics.deadline_power_kw`; 0 without an EV)."""
        sch, t, dt = self.schedule, self.t, self.dt_h
        lower, upper = physics.feasible_power_bounds_kw(
            self.energy_kwh, sch.e_min_kwh[t], sch.e_max_kwh[t], sch.eta_ch[t], sch.eta_dis[t], sch.connected[t],
            self._charge_kw, self._discharge_kw, dt,
        )
        _, p_must = physics.deadline_power_kw(
            np.zeros(self.n_chargers), self.energy_kwh, sch.e_target_kwh[t], np.maximum(sch.departure_step[t] - t, 1),
            lower, upper, self._charge_kw, sch.eta_ch[t], sch.eta_dis[t], dt,
        )
        return p_must

    def step(self, action: np.ndarray):
        request = self.charger_request(action)
        cfg, sch, t, dt = self.config, self.schedule, self.t, self.dt_h
        p_kw, clipped_kw, a_tr, a_abs_max = request.p_kw, request.clipped_kw, request.trade_action, request.action_abs_max
        deadline_shift_kw = request.deadline_shift_kw
        e = self.energy_kwh
        eta_ch, eta_dis = sch.eta_ch[t], sch.eta_dis[t]
        filter_info = None
        if self.power_filter is not None:  # e.g. evsafe.safety.SafetyFilter: acts on the mapped powers
            p_kw, filter_info = self.power_filter(self, request)
        # eq. (4): battery energy
        delta_e = physics.battery_energy_change_kwh(p_kw, eta_ch, eta_dis, dt)
        e_new = e + delta_e
        # eq. (6) x kappa_batt: cycle-ageing cost
        degradation = physics.degradation_cost_aud(delta_e, sch.capacity_kwh[t], cfg.kappa_batt, cfg.cycle_life)

        # station balance, trading, grid exchange
        pv_kw = self._pv[t]
        ev_kw = self._station_of_charger @ p_kw
        net_kw = ev_kw - pv_kw
        fraction = 0.5 * (a_tr + 1.0)
        trade_action_clipped = 0.0
        if a_abs_max > 1.0:  # outside the action box: clip the trading fractions, report it
            clipped_fraction = np.minimum(np.maximum(fraction, 0.0), 1.0)
            trade_action_clipped = float(np.abs(fraction - clipped_fraction).sum())
            fraction = clipped_fraction
        trade_kw, matched_kw = physics.match_trades_kw(net_kw, fraction)
        import_kw, export_kw = physics.grid_exchange_kw(net_kw, trade_kw)
        buy, sell = float(self._buy[t]), float(self._sell[t])
        energy_cost = physics.energy_cost_aud(import_kw, export_kw, buy, sell, dt)  # eq. (13)

        # eq. (12): EVs that leave at the end of this step
        departing = sch.departing[t]
        unmet_kwh = physics.unmet_demand_kwh(sch.e_target_kwh[t], e_new, departing)
        unmet_penalty = cfg.sigma * unmet_kwh

        # network: eq. (11) or exact AC; safety cost eqs. (14)-(16)
        v = self._power_flow(net_kw, t)
        self.last_flow = (net_kw, t)
        vvn = physics.voltage_violation_number(v, cfg.v_lower, cfg.v_upper)
        vva = physics.voltage_violation_amount(v, cfg.v_lower, cfg.v_upper)
        cost = physics.safety_cost(vvn, vva, cfg.beta)

        reward = -(energy_cost + degradation + unmet_penalty)
        info = {
            "cost": cost,
            "vvn": vvn,
            "vva": vva,
            "energy_cost": energy_cost,
            "degradation_cost": degradation,
            "unmet_kwh": unmet_kwh,
            "unmet_penalty": unmet_penalty,
            "trade_kwh": matched_kw * dt,
            "trade_kw": trade_kw,
            "grid_import_kw": import_kw,
            "grid_export_kw": export_kw,
            "pv_kw": pv_kw,
            "ev_kw": ev_kw,
            "station_net_kw": net_kw,
            "station_cost_aud": physics.station_costs_aud(
                import_kw, export_kw, trade_kw, buy, sell, float(self._trade[t]), dt
            ),
            "charger_kw": p_kw,
            "ev_energy_kwh": e_new * sch.connected[t],
            "battery_delta_kwh": delta_e,
            "departing": departing,
            "clipped_kw": float(clipped_kw.sum()),
            "clipped_kw_per_charger": clipped_kw,
            "deadline_shift_kw": deadline_shift_kw,
            "trade_action_clipped": trade_action_clipped,
            "voltages": v,
            "buy_aud_per_kwh": buy,
            "sell_aud_per_kwh": sell,
            "trade_aud_per_kwh": float(self._trade[t]),
            "step": t,
        }
        if filter_info is not None:
            filter_info["filter_v_min_actual_pu"] = float(v.min())
            info.update(filter_info)

        # advance: departures leave, arrivals of the next step plug in
        t += 1
        self.t = t
        self.energy_kwh = np.where(sch.arriving[t], sch.e_arrival_kwh[t], e_new * (1.0 - departing))
        self.voltages_pu = v
        terminated = t >= self.n_steps
        return self._observation(), float(reward), terminated, False, info
