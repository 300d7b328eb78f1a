"""``BatchedEVChargingGrid``: K days of :class:`~evsafe.envs.EVChargingGridEnv` stepped at once.

An SB3 :class:`~stable_baselines3.common.vec_env.VecEnv` whose K sub-environments live in one
process as arrays with a leading batch axis: the charger physics (eqs. 1-6, the action
mappings), trading, accounting, the safety cost and the observation are compiled loops over
``(K, ...)`` (:mod:`evsafe.envs.batched_kernels`, numba) that read each sub-env's day in place
from per-day table stacks (a reset is an index change, not a copy), and LinDistFlow is one
matrix product ``V = [P Q] M^T + v_noload`` for all K. The exact AC model
(``voltage_model="ac"``) runs one lightsim2grid solve per sub-environment (each keeps its own
warm start, as K separate envs do); ``"pandapower"`` likewise.

Contract (tested in ``tests/test_batched_env.py`` against K independent envs to 1e-9):

* sub-environment ``k`` makes exactly the transitions of an ``EVChargingGridEnv`` with the same
  config, scenarios and network, reset with the same seed / options and given the same actions:
  observations, rewards, ``terminated`` and every ``info`` key (same names, same values);
* seeding and reset follow SB3's ``DummyVecEnv``: :meth:`seed` sets ``seed + k`` for the next
  :meth:`reset`, :meth:`set_options` its options (``{"split", "day"}``); a finished day is reset
  at once with no options (a random train day from the sub-environment's own RNG), its last
  observation in ``info["terminal_observation"]`` and ``info["TimeLimit.truncated"] = False``;
* rewards are float64 (``DummyVecEnv`` rounds them to float32).

Not supported (``ValueError`` / ``NotImplementedError``): the safety filter's ``power_filter``
hook, days of different lengths or step sizes in one batch, ``render``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env import VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from evsafe.envs import batched_kernels as kernels
from evsafe.envs.ev_charging_grid import (
    EVChargingGridConfig,
    EVChargingGridEnv,
    choose_day,
    generator_from_state,
)
from evsafe.envs.wrappers import cost_penalty, energy_credit
from evsafe.grid.voltage import make_voltage_model

# per-(step, charger) schedule tables, read in place by the kernels
_SCHEDULE_TABLES = ("connected", "arriving", "departing", "e_arrival_kwh", "e_target_kwh", "capacity_kwh",
                    "e_min_kwh", "e_max_kwh", "eta_ch", "eta_dis", "departure_step")


#: ``info`` keys of a step, in ``EVChargingGridEnv.step``'s order
_INFO_KEYS = ("cost", "vvn", "vva", "energy_cost", "degradation_cost", "unmet_kwh", "unmet_penalty", "trade_kwh",
              "trade_kw", "grid_import_kw", "grid_export_kw", "pv_kw", "ev_kw", "station_net_kw", "station_cost_aud",
              "charger_kw", "ev_energy_kwh", "battery_delta_kwh", "departing", "clipped_kw", "clipped_kw_per_charger",
              "deadline_shift_kw", "trade_action_clipped", "voltages", "buy_aud_per_kwh", "sell_aud_per_kwh",
              "trade_aud_per_kwh", "step")
#: the ``info`` keys of a batched step: ``EVChargingGridEnv.step``'s, then SB3's ``TimeLimit.truncated``
_BATCH_INFO_KEYS = (*_INFO_KEYS, "TimeLimit.truncated")
#: the entries every consumer reads at every step (SB3's replay buffer, the SACL cost buffers):
#: held by each sub-env's ``StepInfo`` from the start
_EAGER_INFO_KEYS = ("cost", "TimeLimit.truncated")
#: the array entries (per station, charger or bus), in ``_INFO_KEYS`` order: row views of ``(K, ...)`` arrays on first use
ARRAY_INFO_KEYS = ("trade_kw", "grid_import_kw", "grid_export_kw", "pv_kw", "ev_kw", "station_net_kw",
                    "station_cost_aud", "charger_kw", "ev_energy_kwh", "battery_delta_kwh", "departing",
                    "clipped_kw_per_charger", "voltages")
#: the other scalar entries, in ``_BATCH_INFO_KEYS`` order: python numbers from ``(K,)`` arrays on first use
LAZY_SCALAR_KEYS = tuple(key for key in _INFO_KEYS if key not in _EAGER_INFO_KEYS and key not in ARRAY_INFO_KEYS)
_LAZY_SET = frozenset(LAZY_SCALAR_KEYS + ARRAY_INFO_KEYS)
#: ``(key, position in LAZY_SCALAR_KEYS + ARRAY_INFO_KEYS, or -1 for an eager key)`` in ``_BATCH_INFO_KEYS`` order
_FILL_ORDER = tuple((key, (LAZY_SCALAR_KEYS + ARRAY_INFO_KEYS).index(key) if key in _LAZY_SET else -1)
                    for key in _BATCH_INFO_KEYS)


class StepInfo(dict):
    """The ``info`` dict of one sub-env's step: a ``dict`` with exactly the keys and values of
    ``EVChargingGridEnv.step``'s ``info`` (plus ``TimeLimit.truncated``), of which only
    ``cost`` and ``TimeLimit.truncated`` (what SB3 and the SACL buffers read every step) are
    stored from the start. The other entries, 14 scalars as python numbers and 13 arrays
    (per station, per charger, per bus) as row views, come from the step's batch arrays and join
    the dict the first time any of them, or the dict as a whole, is used.

    Everything Python code does with a mapping (item access, iteration, ``len``, ``in``, ``get``,
    ``keys`` / ``items`` / ``values``, ``copy``, ``==``, ``repr``, ``dict(info)``, ``{**info}``,
    ``f(**info)``, ``json``, pickling and copying, every method that writes) sees the whole
    dict, in ``EVChargingGridEnv``'s key order (``tests/test_batched_env.py``). Code that reads a
    dict's storage without its methods does not: ``dict.get(info, key)``, equality from an
    ``OrderedDict`` or ``defaultdict`` side, C extensions that iterate the raw dict (orjson,
    msgpack) see the two stored entries until something has made the dict add the rest; call
    ``info.copy()`` first there. Until then an info also keeps its step's batch arrays alive
    (all K rows). Built eagerly, the K dicts of a step would be most of a batched step's time
    (``python -m benchmarks.bench_env --info-cost`` measures it). A
    ``StepInfo`` made directly (``StepInfo(...)``) is a plain dict with nothing to add.
    """

    __slots__ = ("_batch", "_row")

    @classmethod
    def fromkeys(cls, iterable, value=None):  # a plain dict: a StepInfo's entries come from a step
        return dict.fromkeys(iterable, value)

    def _pending(self) -> bool:
        return getattr(self, "_batch", None) is not None

    def _fill(self) -> None:
        batch = getattr(self, "_batch", None)
        if batch is None:
            return
        self._batch = None
        scalars, arrays = batch
        row, own = self._row, dict.copy(self)
        values = [a.item(row) for a in scalars] + [a[row] for a in arrays]  # _LAZY_KEYS order
        dict.clear(self)
        # _BATCH_INFO_KEYS order; what the dict held wins (cost, entries written since, ...)
        dict.update(self, [(key, own.pop(key)) if key in own else (key, values[i]) for key, i in _FILL_ORDER
                           if i >= 0 or key in own])
        dict.update(self, own)  # entries added since (terminal_observation, ...), in their order

    def __missing__(self, key):
        if not self._pending():
            raise KeyError(key)
        self._fill()
        return dict.__getitem__(self, key)

    def get(self, key, default=None):
        if key in _LAZY_SET:
            self._fill()
        return dict.get(self, key, default)

    def __contains__(self, key) -> bool:
        return dict.__contains__(self, key) or (key in _LAZY_SET and self._pending())

    def __len__(self) -> int:
        self._fill()
        return dict.__len__(self)

    def __iter__(self):
        self._fill()
        return dict.__iter__(self)

    def __reversed__(self):
        self._fill()
        return dict.__reversed__(self)

    def keys(self):
        self._fill()
        return dict.keys(self)

    def values(self):
        self._fill()
        return dict.values(self)

    def items(self):
        self._fill()
        return dict.items(self)

    def copy(self) -> dict:
        self._fill()
        return dict.copy(self)

    def __eq__(self, other) -> bool:
        self._fill()
        if isinstance(other, StepInfo):
            other._fill()
        return dict.__eq__(self, other)

    def __ne__(self, other) -> bool:
        return not self == other

    __hash__ = None  # as dict

    def __repr__(self) -> str:
        self._fill()
        return dict.__repr__(self)

    def __setitem__(self, key, value) -> None:
        if key in _LAZY_SET:
            self._fill()
        dict.__setitem__(self, key, value)

    def __delitem__(self, key) -> None:
        self._fill()
        dict.__delitem__(self, key)

    def pop(self, key, *default):
        self._fill()
        return dict.pop(self, key, *default)

    def popitem(self):
        self._fill()
        return dict.popitem(self)

    def setdefault(self, key, default=None):
        self._fill()
        return dict.setdefault(self, key, default)

    def update(self, *args, **kwargs) -> None:
        self._fill()
        dict.update(self, *args, **kwargs)

    def clear(self) -> None:
        self._batch = None
        dict.clear(self)

    def __or__(self, other):
        return self.copy() | other

    def __ror__(self, other):
        return dict(other) | self.copy()

    def __ior__(self, other):
        self.update(other)
        return self

    def __reduce_ex__(self, protocol):  # pickles / copies as the plain dict it stands for
        return dict, (self.copy(),)


def step_infos(cost: np.ndarray, scalars: Sequence[np.ndarray], arrays: Sequence[np.ndarray]) -> list[StepInfo]:
    """One :class:`StepInfo` per sub-env of a step: ``cost`` ``(K,)``, the step's other scalar
    entries (one ``(K,)`` array per key of :data:`LAZY_SCALAR_KEYS`, in that order) and its
    arrays (one ``(K, ...)`` array per key of :data:`ARRAY_INFO_KEYS`)."""
    if len(scalars) != len(LAZY_SCALAR_KEYS) or len(arrays) != len(ARRAY_INFO_KEYS):
        raise ValueError(f"step_infos: {len(scalars)} scalar and {len(arrays)} array columns for "
                         f"{len(LAZY_SCALAR_KEYS)} scalar and {len(ARRAY_INFO_KEYS)} array info keys")
    batch = (scalars, arrays)
    infos = []
    for k, c in enumerate(cost.tolist()):
        info = StepInfo((("cost", c), ("TimeLimit.truncated", False)))  # a day ends by termination only
        info._batch, info._row = batch, k
        infos.append(info)
    return infos


class BatchedEVChargingGrid(VecEnv):
    """K sub-environments of :class:`EVChargingGridEnv` as one array-stepped SB3 ``VecEnv``.

    Args:
        n_envs: K.
        config, scenarios, network, **kwargs: as for :class:`EVChargingGridEnv` (shared by all K).
    """
    def __init__(self, n_envs: int, config: EVChargingGridConfig | None = None, scenarios: Any = None,
                 network: Any = None, **kwargs: Any) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"BatchedEVChargingGrid: n_envs must be a positive integer, got {n_envs!r}")
        template = EVChargingGridEnv(config, scenarios=scenarios, network=network, **kwargs)
        self.template = template
        self.config = cfg = template.config
        self.network = template.network
        self.scenarios = template.scenarios
        self.render_mode = None
        k = int(n_envs)
        self._rows = np.arange(k)
        self.n_stations, self.n_chargers, self.n_bus = template.n_stations, template.n_chargers, template.n_bus
        self.n_charger_actions, self.n_trade_actions = template.n_charger_actions, template.n_trade_actions
        self.obs_slices = template.obs_slices
        self.charger_station = template.charger_station
        self._charge_kw, self._discharge_kw = template._charge_kw, template._discharge_kw
        self._station_of_charger_t = np.ascontiguousarray(template._station_of_charger.T)  # (n_ch, n_st)
        self._bus_of_station_t = np.ascontiguousarray(template._bus_of_station.T)  # (n_st, n_bus)
        self._v_mid, self._v_half_inv = template._v_mid, template._v_half_inv
        self._extended = cfg.observation == "extended"
        if cfg.voltage_model == "lindistflow":
            lin = template.voltage_model
            self._m_t = np.ascontiguousarray(lin._m.T)  # (2 n_bus, n_bus)
            self._v_noload = lin.v_noload_pu
            self._models = None
        else:  # one model (own warm start) per sub-environment
            extra = {"tol_pu": cfg.ac_tol_pu} if cfg.voltage_model == "ac" else {}
            self._models = [make_voltage_model(cfg.voltage_model, self.network, **extra) for _ in range(k)]
        self._action_col = {"charger": np.arange(self.n_chargers), "station": np.asarray(self.charger_station),
                            "fleet": np.zeros(self.n_chargers, dtype=np.int64)}[cfg.action_granularity].astype(np.int64)
        if cfg.action_mode not in kernels.ACTION_MODE_CODES:
            raise ValueError(f"BatchedEVChargingGrid: action_mode {cfg.action_mode!r} is not supported (supported: "
                             f"{', '.join(kernels.ACTION_MODE_CODES)}); step it with single envs "
                             f"(train.vec_env: dummy)")
        self._mode = kernels.ACTION_MODE_CODES[cfg.action_mode]
        self._er_start = self.obs_slices["chargers"].start + 1
        self._v_start = self.obs_slices["voltages"].start
        self._ext_start = self.obs_slices["chargers_extended"].start if self._extended else 0
        # every day met so far: its row ("slot") in the (n_days, n_steps [+ 1], ...) stacks
        self._slot_of: dict[tuple[str, int], int] = {}
        self._stacks: dict[str, np.ndarray] | None = None
        self._np_random: list[np.random.Generator | None] = [None] * k
        self.n_steps: int | None = None
        self.dt_h: float | None = None
        self.t = np.zeros(k, dtype=np.int64)
        self.slot = np.zeros(k, dtype=np.int64)
        self.split = ["train"] * k
        self.day_index = np.full(k, -1, dtype=np.int64)
        self.day_name: list[str | None] = [None] * k
        self.energy_kwh = np.zeros((k, self.n_chargers))
        self.voltages_pu = np.full((k, self.n_bus), self.network.v0_pu)
        self._voltages_shared = False
        #: the last step's battery energy change per charger, kWh, ``(K, n_chargers)`` (the
        #: ``battery_delta_kwh`` of its infos, for :class:`BatchedRewardShaping`)
        self.last_battery_delta_kwh: np.ndarray | None = None
        self._actions: np.ndarray | None = None
        super().__init__(k, template.observation_space, template.action_space)

    # --- days ----------------------------------------------------------------------------------
    def _day(self, split: str, day: int) -> int:
        """The slot of ``(split, day)`` in the stacks (its tables built once with the template
        env's loader and written there the first time the day is met)."""
        key = (split, day)
        if key in self._slot_of:
            return self._slot_of[key]
        env = self.template
        env._load_day(env.scenarios.days(split)[day])
        sch = env.schedule
        d = {name: np.asarray(getattr(sch, name)) for name in _SCHEDULE_TABLES}
        d.update(static_obs=env._static_obs, buy=env._buy, sell=env._sell, trade=env._trade, pv=env._pv,
                 base_p=env._base_p_t, base_q=env._base_q_t, inv_capacity=env._inv_capacity)
        if self._extended:
            d.update(steps_left=env._steps_left, inv_full_step_kwh=env._inv_full_step_kwh)
        # the chargers each kernel computes at a step (the others' outputs are zeros there):
        # with an EV (observation), with an EV or one arriving at the next step (charger step)
        connected = d["connected"] > 0.0
        d["connected_n"], d["connected_idx"] = kernels.active_chargers(connected)
        active = connected.copy()
        active[:-1] |= d["arriving"][1:]
        d["active_n"], d["active_idx"] = kernels.active_chargers(active)
        if self._stacks is None:
            self.n_steps, self.dt_h = env.n_steps, env.dt_h
            self._stacks = {name: np.zeros((8, *v.shape), dtype=v.dtype) for name, v in d.items()}
            self._names: list[str] = []
        elif env.n_steps != self.n_steps or env.dt_h != self.dt_h:
            raise ValueError(f"BatchedEVChargingGrid: day {env.scenario.name!r} has {env.n_steps} steps of "
                             f"{env.dt_h} h, the batch {self.n_steps} of {self.dt_h} h (all days must match)")
        slot = len(self._slot_of)
        if slot == len(self._stacks["buy"]):  # full: double the stacks
            self._stacks = {name: np.concatenate([a, np.zeros_like(a)]) for name, a in self._stacks.items()}
        for name, value in d.items():
            self._stacks[name][slot] = value
        self._slot_of[key] = slot
        self._names.append(env.scenario.name)
        return slot

    def load_days(self, split: str = "train") -> int:
        """Build the tables of every day of ``split`` now (otherwise each day's are built the first
        time a sub-env meets it). Returns the
        number of days loaded; transitions are the same either way."""
        n_days = len(self.scenarios.days(split))
        for day in range(n_days):
            self._day(split, day)
        return n_days

    def _reset_one(self, k: int, seed: int | None, options: dict[str, Any] | None) -> dict[str, Any]:
        """Reset sub-environment ``k`` exactly as ``EVChargingGridEnv.reset(seed=, options=)``."""
        if seed is not None:
            self._np_random[k], _ = seeding.np_random(seed)
        elif self._np_random[k] is None:
            self._np_random[k], _ = seeding.np_random()
        split, day = choose_day(self.scenarios, options, self._np_random[k])
        slot = self._day(split, day)
        st = self._stacks
        if self._voltages_shared:  # the last step's infos hold rows of voltages_pu: write a copy
            self.voltages_pu, self._voltages_shared = self.voltages_pu.copy(), False
        self.slot[k], self.t[k] = slot, 0
        self.split[k], self.day_index[k], self.day_name[k] = split, day, self._names[slot]
        self.energy_kwh[k] = np.where(st["arriving"][slot, 0], st["e_arrival_kwh"][slot, 0], 0.0)
        if self._models is not None:
            self._models[k].reset()
        rows = np.array([k])
        self.voltages_pu[k] = self._voltages(-st["pv"][[slot], 0], rows)[0]
        return {"day": self._names[slot], "day_index": day, "split": split, "voltages": self.voltages_pu[k].copy()}

    def _voltages(self, station_net_kw: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Bus voltages ``(len(rows), n_bus)`` for the stations' net power of sub-envs ``rows``."""
        st, slot, t = self._stacks, self.slot[rows], self.t[rows]
        if self._models is None:
            pq = np.empty((len(rows), 2 * self.n_bus))
            kernels.gather_base_load(slot, t, st["base_p"], st["base_q"], pq)
            pq[:, :self.n_bus] += station_net_kw @ self._bus_of_station_t
            v = pq @ self._m_t  # eq. (11) for every sub-env at once
            v += self._v_noload
            return v
        p = st["base_p"][slot, t] + station_net_kw @ self._bus_of_station_t
        q = st["base_q"][slot, t]
        return np.stack([self._models[k].voltages(p[i], q[i]) for i, k in enumerate(rows)])

    def _observations(self, rows: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The observations of sub-envs ``rows``, written into ``out`` (a new ``(K, obs_dim)``
        float32 array by default; rows not in ``rows`` are left as they are)."""
        st = self._stacks
        if out is None:  # every entry of the rows in ``rows`` is written
            alloc = np.empty if rows is self._rows else np.zeros
            out = alloc((self.num_envs, *self.observation_space.shape), dtype=np.float32)
        ext = (st["steps_left"], st["inv_full_step_kwh"]) if self._extended else (st["inv_capacity"],) * 2
        kernels.observations(rows, self.slot, self.t, self.energy_kwh, self.voltages_pu, st["static_obs"],
                             st["e_target_kwh"], st["inv_capacity"], *ext, st["connected_n"], st["connected_idx"],
                             self._er_start, self._v_start,
                             self._v_mid, self._v_half_inv, self._extended, self._ext_start, 1.0 / self.n_steps, out)
        return out

    # --- exact resume at a day boundary ----------------------------------------------------------
    def day_states(self) -> list[tuple[str, int, dict[str, Any]]]:
        """Per sub-env ``(split, day index, state of its day-drawing generator)``: what, with the
        observations, a checkpoint taken right after every sub-env started a day needs to put
        the batch back (:meth:`restore_day_states`)."""
        return [(str(self.split[k]), int(self.day_index[k]), self._np_random[k].bit_generator.state)
                for k in range(self.num_envs)]

    def restore_day_states(self, states: Sequence[tuple[str, int, dict[str, Any]]]) -> np.ndarray:
        """Start each sub-env on the day of ``states`` (:meth:`day_states`) with its generator in the
        saved state; returns the observations, ``(K, obs_dim)``."""
        if len(states) != self.num_envs:
            raise ValueError(f"restore_day_states: {len(states)} states for {self.num_envs} sub-envs")
        for k, (split, day, rng_state) in enumerate(states):
            self.reset_infos[k] = self._reset_one(k, None, {"split": split, "day": int(day)})
            self._np_random[k] = generator_from_state(rng_state)
        return self._observations(self._rows)

    # --- VecEnv API ----------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        for k in range(self.num_envs):
            self.reset_infos[k] = self._reset_one(k, self._seeds[k], self._options[k])
        self._reset_seeds()
        self._reset_options()
        return self._observations(self._rows)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._stacks is None:
            raise RuntimeError("BatchedEVChargingGrid.step called before reset (or after close)")
        cfg, st, rows, slot, t, dt = self.config, self._stacks, self._rows, self.slot, self.t, self.dt_h
        k_envs, n_ca, n_ta, n_ch, n_st = self.num_envs, self.n_charger_actions, self.n_trade_actions, self.n_chargers, self.n_stations
        a = np.asarray(self._actions, dtype=np.float64).reshape(k_envs, -1)
        if a.shape[1] != n_ca + n_ta:
            raise ValueError(f"actions must have shape ({k_envs}, {n_ca + n_ta}), got {np.shape(self._actions)}")
        over = np.empty(k_envs, dtype=bool)
        if not kernels.check_actions(a, over):
            raise ValueError("actions contain non-finite values")
        buy, sell, trade_price, pv_kw = np.empty(k_envs), np.empty(k_envs), np.empty(k_envs), np.empty((k_envs, n_st))
        departing = np.empty((k_envs, n_ch), dtype=bool)
        kernels.gather_step(slot, t, st["buy"], st["sell"], st["trade"], st["pv"], st["departing"],
                            buy, sell, trade_price, pv_kw, departing)

        # chargers: eqs. (1)-(6) and (12), one compiled loop over K x n_chargers
        p_kw, clipped_kw, delta_e, e_next, ev_energy = (np.empty((k_envs, n_ch)) for _ in range(5))
        charger_rows = np.empty((k_envs, 4))
        kernels.charger_step(a, self._action_col, self._mode, over, slot, t, self.energy_kwh,
                             st["connected"], st["e_min_kwh"], st["e_max_kwh"], st["eta_ch"], st["eta_dis"],
                             st["e_target_kwh"], st["capacity_kwh"], st["departing"], st["departure_step"],
                             st["arriving"], st["e_arrival_kwh"], st["active_n"], st["active_idx"],
                             self._charge_kw, self._discharge_kw, dt,
                             cfg.kappa_batt * 0.5, cfg.cycle_life, p_kw, clipped_kw, delta_e, e_next, ev_energy,
                             charger_rows)
        degradation, unmet_kwh, clipped_total, deadline_shift_kw = charger_rows.T
        unmet_penalty = cfg.sigma * unmet_kwh

        # stations: trading, grid exchange, eq. (13)
        ev_kw = p_kw @ self._station_of_charger_t
        net_kw, trade_kw, import_kw, export_kw, station_cost = (np.empty((k_envs, n_st)) for _ in range(5))
        station_rows = np.empty((k_envs, 3))
        kernels.station_step(ev_kw, pv_kw, a, n_ca, n_ta == 0, over, buy, sell, trade_price, dt,
                             net_kw, trade_kw, import_kw, export_kw, station_cost, station_rows)
        energy_cost, matched, trade_action_clipped = station_rows.T

        # network: eq. (11) or exact AC; eqs. (14)-(16)
        v = self._voltages(net_kw, rows)
        vvn = np.empty(k_envs, dtype=np.int64)
        voltage_rows = np.empty((k_envs, 2))
        kernels.voltage_cost(v, cfg.v_lower, cfg.v_upper, cfg.beta, vvn, voltage_rows)
        vva, cost = voltage_rows.T
        reward = -(energy_cost + degradation + unmet_penalty)

        # one info dict per sub-env (StepInfo): cost now, the other entries from these batch
        # arrays when first used (python numbers for the scalars, row views for the arrays)
        scalars = (vvn, vva, energy_cost, degradation, unmet_kwh, unmet_penalty, matched * dt, clipped_total,
                   deadline_shift_kw, trade_action_clipped, buy, sell, trade_price, t.copy())
        arrays = (trade_kw, import_kw, export_kw, pv_kw, ev_kw, net_kw, station_cost, p_kw, ev_energy, delta_e,
                  departing, clipped_kw, v)
        infos = step_infos(cost, scalars, arrays)

        # advance: departures leave, the next step's arrivals plug in (e_next, from the kernel)
        self.t = t = t + 1
        self.energy_kwh = e_next
        self.voltages_pu = v  # shared with info["voltages"]: _reset_one copies before it writes a row
        self._voltages_shared = True
        self.last_battery_delta_kwh = delta_e
        obs = self._observations(rows)
        dones = t >= self.n_steps
        if dones.any():
            done_rows = np.flatnonzero(dones)
            for k in done_rows:
                infos[k]["terminal_observation"] = obs[k].copy()
                self.reset_infos[k] = self._reset_one(int(k), None, None)
            self._observations(done_rows, out=obs)
        return obs, reward, dones, infos

    def close(self) -> None:
        self._stacks, self._slot_of = None, {}

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None] * len(self._indices(indices))
        value = getattr(self.template, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise NotImplementedError("BatchedEVChargingGrid: sub-environments share one template; set_attr is not supported")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise NotImplementedError("BatchedEVChargingGrid: env_method is not supported (no per-env objects)")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


class BatchedRewardShaping(VecEnvWrapper):
    """The training reward wrappers of ``evsafe.training.run.make_env`` for a whole batch:
    :class:`~evsafe.envs.EnergyCreditReward` (``+ price x sum(battery_delta_kwh)``) and then
    :class:`~evsafe.algos.CostPenaltyReward` (``- mu x cost``), through the same definitions
    (:func:`evsafe.envs.wrappers.energy_credit`, :func:`~evsafe.envs.wrappers.cost_penalty`) and
    with the same ``info`` entries (``raw_reward``, ``energy_credit_aud``). ``price`` / ``mu`` ``None`` leave that wrapper out."""
    def __init__(self, venv: VecEnv, price_aud_per_kwh: float | None = None, mu: float | None = None) -> None:
        super().__init__(venv)
        self.price_aud_per_kwh = None if price_aud_per_kwh is None else float(price_aud_per_kwh)
        self.mu = None if mu is None else float(mu)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.asarray(rewards, dtype=np.float64).copy()
        # sum(battery_delta_kwh) per sub-env from the batch array (the same pairwise sums as each
        # info's row, without making every StepInfo add its entries)
        delta = getattr(self.venv.unwrapped, "last_battery_delta_kwh", None)
        delta_sums = None if delta is None or self.price_aud_per_kwh is None else delta.sum(axis=1).tolist()
        for k, info in enumerate(infos):  # the step's own dicts: their new entries are added in place
            if self.price_aud_per_kwh is not None:
                battery_kwh = delta_sums[k] if delta_sums is not None else float(np.sum(info["battery_delta_kwh"]))
                rewards[k], entries = energy_credit(rewards[k], battery_kwh, self.price_aud_per_kwh, info)
                info.update(entries)
            if self.mu is not None:
                rewards[k], entries = cost_penalty(rewards[k], info["cost"], self.mu, info)
                info.update(entries)
        return obs, rewards, dones, infos


def make_batched_training_env(config, scenarios) -> VecEnv:
    """The batched equivalent of ``evsafe.training.run.make_training_env(config, scenarios)``:
    ``train.n_envs`` sub-envs of ``config.env`` in a :class:`BatchedEVChargingGrid`, in a
    ``VecMonitor`` (episode return / length in ``info["episode"]``, as ``Monitor``), with
    :class:`BatchedRewardShaping` for ``train.energy_credit_aud_per_kwh > 0`` and the penalised
    algorithms' ``cost_penalty_mu``. ``evsafe.training.run.make_training_env`` calls it for
    ``train.vec_env: batched`` (and ``auto`` without the filter; ``evsafe train --n-envs K``).

    Raises:
        ValueError: ``safety_filter.enabled`` (the filter wraps single envs only).
    """
    if config.safety_filter.enabled:
        raise ValueError("make_batched_training_env: the voltage safety filter is not supported by "
                         "BatchedEVChargingGrid; train behind it with single envs")
    venv: VecEnv = VecMonitor(BatchedEVChargingGrid(config.train.n_envs, config.env, scenarios=scenarios))
    price = config.train.energy_credit_aud_per_kwh if config.train.energy_credit_aud_per_kwh > 0 else None
    mu = float(config.algo_params()["cost_penalty_mu"]) if config.spec.penalised else None
    if price is not None or mu is not None:
        venv = BatchedRewardShaping(venv, price, mu)
    return venv
