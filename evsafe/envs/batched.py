"""``BatchedEVChargingGrid``: K days of :class:`~evsafe.envs.EVChargingGridEnv` stepped at once.

An SB3 :class:`~stable_baselines3.common.vec_env.VecEnv` whose K sub-environments live in one
process as arrays with a leading batch axis: the charger physics (eqs. 1-6, the action
mappings), trading, accounting and the safety cost are array operations over ``(K, ...)``, and
LinDistFlow is one matrix product ``V = [P Q] M^T + v_noload`` for all K. The exact AC model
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
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from evsafe.envs import physics
from evsafe.envs.ev_charging_grid import EVChargingGridConfig, EVChargingGridEnv, choose_day
from evsafe.grid.voltage import make_voltage_model

# per-(step, charger) schedule tables gathered each step
_SCHEDULE_TABLES = ("connected", "arriving", "departing", "e_arrival_kwh", "e_target_kwh", "capacity_kwh",
                    "e_min_kwh", "e_max_kwh", "eta_ch", "eta_dis", "departure_step")


#: ``info`` keys of a step, in ``EVChargingGridEnv.step``'s order
_INFO_KEYS = ("cost", "vvn", "vva", "energy_cost", "degradation_cost", "unmet_kwh", "unmet_penalty", "trade_kwh",
              "trade_kw", "grid_import_kw", "grid_export_kw", "pv_kw", "ev_kw", "station_net_kw", "station_cost_aud",
              "charger_kw", "ev_energy_kwh", "battery_delta_kwh", "departing", "clipped_kw", "clipped_kw_per_charger",
              "deadline_shift_kw", "trade_action_clipped", "voltages", "buy_aud_per_kwh", "sell_aud_per_kwh",
              "trade_aud_per_kwh", "step")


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
        self._obs_er, self._obs_v = template._obs_er, template._obs_v
        self._extended = cfg.observation == "extended"
        if self._extended:
            self._obs_laxity, self._obs_headroom = template._obs_laxity, template._obs_headroom
        if cfg.voltage_model == "lindistflow":
            lin = template.voltage_model
            self._m_t = np.ascontiguousarray(lin._m.T)  # (2 n_bus, n_bus)
            self._v_noload = lin.v_noload_pu
            self._models = None
        else:  # one model (own warm start) per sub-environment
            extra = {"tol_pu": cfg.ac_tol_pu} if cfg.voltage_model == "ac" else {}
            self._models = [make_voltage_model(cfg.voltage_model, self.network, **extra) for _ in range(k)]
        self._day_cache: dict[tuple[str, int], dict[str, Any]] = {}
        self._np_random: list[np.random.Generator | None] = [None] * k
        self.n_steps: int | None = None
        self.dt_h: float | None = None
        self.t = np.zeros(k, dtype=np.int64)
        self.split = ["train"] * k
        self.day_index = np.full(k, -1, dtype=np.int64)
        self.day_name: list[str | None] = [None] * k
        self._tables: dict[str, np.ndarray] | None = None
        self.energy_kwh = np.zeros((k, self.n_chargers))
        self.voltages_pu = np.full((k, self.n_bus), self.network.v0_pu)
        self._actions: np.ndarray | None = None
        super().__init__(k, template.observation_space, template.action_space)

    # --- days ----------------------------------------------------------------------------------
    def _day(self, split: str, day: int) -> dict[str, Any]:
        """The per-day tables of ``(split, day)`` (built once with the template env's loader)."""
        key = (split, day)
        if key not in self._day_cache:
            env = self.template
            env._load_day(env.scenarios.days(split)[day])
            sch = env.schedule
            d = {name: np.asarray(getattr(sch, name)) for name in _SCHEDULE_TABLES}
            d.update(static_obs=env._static_obs, buy=env._buy, sell=env._sell, trade=env._trade, pv=env._pv,
                     base_p=env._base_p_t, base_q=env._base_q_t, inv_capacity=env._inv_capacity, n_steps=env.n_steps, dt_h=env.dt_h,
                     name=env.scenario.name)
            if self._extended:
                d.update(steps_left=env._steps_left, inv_full_step_kwh=env._inv_full_step_kwh)
            self._day_cache[key] = d
        return self._day_cache[key]

    def _reset_one(self, k: int, seed: int | None, options: dict[str, Any] | None) -> dict[str, Any]:
        """Reset sub-environment ``k`` exactly as ``EVChargingGridEnv.reset(seed=, options=)``."""
        if seed is not None:
            self._np_random[k], _ = seeding.np_random(seed)
        elif self._np_random[k] is None:
            self._np_random[k], _ = seeding.np_random()
        split, day = choose_day(self.scenarios, options, self._np_random[k])
        d = self._day(split, day)
        if self._tables is None:
            self.n_steps, self.dt_h = d["n_steps"], d["dt_h"]
            self._tables = {name: np.zeros((self.num_envs, *np.shape(v)), dtype=np.asarray(v).dtype)
                            for name, v in d.items() if isinstance(v, np.ndarray)}
        elif d["n_steps"] != self.n_steps or d["dt_h"] != self.dt_h:
            raise ValueError(f"BatchedEVChargingGrid: day {d['name']!r} has {d['n_steps']} steps of {d['dt_h']} h, "
                             f"the batch {self.n_steps} of {self.dt_h} h (all days must match)")
        for name, table in self._tables.items():
            table[k] = d[name]
        self.split[k], self.day_index[k], self.day_name[k] = split, day, d["name"]
        self.t[k] = 0
        tb = self._tables
        self.energy_kwh[k] = np.where(tb["arriving"][k, 0], tb["e_arrival_kwh"][k, 0], 0.0)
        if self._models is not None:
            self._models[k].reset()
        rows = np.array([k])
        self.voltages_pu[k] = self._voltages(-tb["pv"][rows, 0], rows)[0]
        return {"day": d["name"], "day_index": day, "split": split, "voltages": self.voltages_pu[k].copy()}

    def _voltages(self, station_net_kw: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Bus voltages ``(len(rows), n_bus)`` for the stations' net power of sub-envs ``rows``."""
        tb = self._tables
        ix = self._index(rows)
        p = tb["base_p"][ix] + station_net_kw @ self._bus_of_station_t
        q = tb["base_q"][ix]
        if self._models is None:
            v = np.hstack([p, q]) @ self._m_t  # eq. (11) for every sub-env at once
            v += self._v_noload
            return v
        return np.stack([self._models[k].voltages(p[i], q[i]) for i, k in enumerate(rows)])

    def _index(self, rows: np.ndarray):
        """Index of step ``t[k]`` of sub-envs ``rows`` into a ``(K, n_steps + 1, ...)`` table: a
        basic slice (a view, no copy) when they are all of the batch at one step, else fancy."""
        t = self.t[rows]
        if len(rows) == self.num_envs and (t == t[0]).all():
            return (slice(None), int(t[0]))
        return (rows, t)

    def _observations(self, rows: np.ndarray) -> np.ndarray:
        tb, e = self._tables, self.energy_kwh[rows]
        ix = self._index(rows)
        obs = tb["static_obs"][ix].copy()
        target = tb["e_target_kwh"][ix]
        inv_cap = tb["inv_capacity"][ix]
        obs[:, self._obs_er] = np.maximum(target - e, 0.0) * inv_cap
        obs[:, self._obs_v] = (self.voltages_pu[rows] - self._v_mid) * self._v_half_inv
        if self._extended:
            gap = target - e
            laxity = ((tb["steps_left"][ix] - np.maximum(gap, 0.0) * tb["inv_full_step_kwh"][ix])
                      * (1.0 / self.n_steps))
            obs[:, self._obs_laxity] = np.clip(laxity, -1.0, 1.0)
            obs[:, self._obs_headroom] = np.maximum(-gap, 0.0) * inv_cap
        return obs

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
        if self._tables is None:
            raise RuntimeError("BatchedEVChargingGrid.step called before reset")
        cfg, tb, rows, t, dt = self.config, self._tables, self._rows, self.t, self.dt_h
        k_envs, n_ca, n_ta = self.num_envs, self.n_charger_actions, self.n_trade_actions
        a = np.asarray(self._actions, dtype=np.float64).reshape(k_envs, -1)
        if a.shape[1] != n_ca + n_ta:
            raise ValueError(f"actions must have shape ({k_envs}, {n_ca + n_ta}), got {np.shape(self._actions)}")
        a_abs_max = np.abs(a).max(axis=1)
        if not np.isfinite(a_abs_max).all():
            raise ValueError("actions contain non-finite values")
        a_ch, a_tr = a[:, :n_ca], a[:, n_ca:]
        if cfg.action_granularity == "station":
            a_ch = a_ch[:, self.charger_station]
        elif cfg.action_granularity == "fleet":
            a_ch = np.repeat(a_ch[:, :1], self.n_chargers, axis=1)
        ix = self._index(rows)  # views into the tables: copy what info keeps (an auto-reset rewrites rows)
        buy, sell, trade_price = tb["buy"][ix], tb["sell"][ix], tb["trade"][ix]
        if n_ta == 0:
            a_tr = np.repeat(physics.greedy_trade_action(buy, sell)[:, None], self.n_stations, axis=1)
        e = self.energy_kwh
        g = {name: tb[name][ix] for name in _SCHEDULE_TABLES}
        eta_ch, eta_dis = g["eta_ch"], g["eta_dis"]
        p_req = physics.action_to_power_kw(a_ch, self._charge_kw, self._discharge_kw)
        lower, upper = physics.feasible_power_bounds_kw(e, g["e_min_kwh"], g["e_max_kwh"], eta_ch, eta_dis,
                                                        g["connected"], self._charge_kw, self._discharge_kw, dt)
        p_kw, clipped_kw = physics.project_power_kw(p_req, lower, upper)
        deadline_shift_kw = np.zeros(k_envs)
        if cfg.action_mode != "power":
            p_power_mode = p_kw
            a_dl = np.clip(a_ch, -1.0, 1.0)
            if cfg.action_mode == "deadline_g2v":
                a_dl = 0.5 * (a_dl + 1.0)
            p_kw, _ = physics.deadline_power_kw(a_dl, e, g["e_target_kwh"],
                                                np.maximum(g["departure_step"] - t[:, None], 1),
                                                lower, upper, self._charge_kw, eta_ch, eta_dis, dt)
            deadline_shift_kw = np.abs(p_kw - p_power_mode).sum(axis=1)
            clipped_kw = np.maximum(np.abs(a_ch) - 1.0, 0.0) * np.where(a_ch >= 0, self._charge_kw, self._discharge_kw)
        delta_e = physics.battery_energy_change_kwh(p_kw, eta_ch, eta_dis, dt)
        e_new = e + delta_e
        degradation = cfg.kappa_batt * 0.5 * (np.abs(delta_e) / g["capacity_kwh"]).sum(axis=1) / cfg.cycle_life

        pv_kw = tb["pv"][ix].copy()
        ev_kw = p_kw @ self._station_of_charger_t
        net_kw = ev_kw - pv_kw
        fraction = 0.5 * (a_tr + 1.0)
        trade_action_clipped = np.zeros(k_envs)
        over = a_abs_max > 1.0
        if over.any():
            clipped_fraction = np.minimum(np.maximum(fraction, 0.0), 1.0)
            trade_action_clipped = np.where(over, np.abs(fraction - clipped_fraction).sum(axis=1), 0.0)
            fraction = np.where(over[:, None], clipped_fraction, fraction)
        offer = fraction * np.maximum(-net_kw, 0.0)
        bid = fraction * np.maximum(net_kw, 0.0)
        total_offer, total_bid = offer.sum(axis=1), bid.sum(axis=1)
        matched = np.minimum(total_offer, total_bid)
        ok = matched > 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            trade_kw = np.where(ok[:, None], bid * (matched / total_bid)[:, None] - offer * (matched / total_offer)[:, None], 0.0)
        matched = np.where(ok, matched, 0.0)
        import_kw, export_kw = physics.grid_exchange_kw(net_kw, trade_kw)
        energy_cost = (import_kw * buy[:, None] - export_kw * sell[:, None]).sum(axis=1) * dt
        departing = g["departing"].copy()
        unmet_kwh = (np.maximum(g["e_target_kwh"] - e_new, 0.0) * departing).sum(axis=1)
        unmet_penalty = cfg.sigma * unmet_kwh

        v = self._voltages(net_kw, rows)
        vvn = np.count_nonzero(v > cfg.v_upper, axis=1) + np.count_nonzero(v < cfg.v_lower, axis=1)
        vva = (np.maximum(v - cfg.v_upper, 0.0) + np.maximum(cfg.v_lower - v, 0.0)).sum(axis=1)
        cost = cfg.beta * vvn + (1.0 - cfg.beta) * vva
        reward = -(energy_cost + degradation + unmet_penalty)
        station_cost = (import_kw * buy[:, None] - export_kw * sell[:, None] + trade_kw * trade_price[:, None]) * dt
        ev_energy = e_new * g["connected"]

        # one info dict per sub-env, keys in EVChargingGridEnv.step's order; lists of python floats
        # for its scalars and row views (list(array) iterates in C) for its arrays
        columns = (
            cost.tolist(), vvn.tolist(), vva.tolist(), energy_cost.tolist(), degradation.tolist(), unmet_kwh.tolist(),
            unmet_penalty.tolist(), (matched * dt).tolist(), list(trade_kw), list(import_kw), list(export_kw),
            list(pv_kw), list(ev_kw), list(net_kw), list(station_cost), list(p_kw), list(ev_energy), list(delta_e),
            list(departing), clipped_kw.sum(axis=1).tolist(), list(clipped_kw), deadline_shift_kw.tolist(),
            trade_action_clipped.tolist(), list(v), buy.tolist(), sell.tolist(), trade_price.tolist(), t.tolist(),
        )
        infos = infos_from_columns(columns)

        t_next = t + 1
        self.t = t_next
        ix = self._index(rows)
        self.energy_kwh = np.where(tb["arriving"][ix], tb["e_arrival_kwh"][ix], e_new * (1.0 - departing))
        self.voltages_pu = v.copy()  # info["voltages"] keeps v; an auto-reset rewrites rows of this
        obs = self._observations(rows)
        dones = t_next >= self.n_steps
        for k in np.flatnonzero(dones):
            infos[k]["TimeLimit.truncated"] = False
            infos[k]["terminal_observation"] = obs[k].copy()
            self.reset_infos[k] = self._reset_one(int(k), None, None)
        if dones.any():
            obs[dones] = self._observations(np.flatnonzero(dones))
        for k in np.flatnonzero(~dones):
            infos[k]["TimeLimit.truncated"] = False
        return obs, reward, dones, infos

    def close(self) -> None:
        self._day_cache.clear()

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


def infos_from_columns(columns: Sequence[Sequence[Any]]) -> list[dict[str, Any]]:
    """One ``info`` dict per sub-env from the step's columns (one sequence of K values per key of
    ``EVChargingGridEnv.step``'s ``info``, in that order). The cost of this Python-level work is
    fixed per sub-env and step (``experiments/bench_env.py --info-cost`` measures it)."""
    return [dict(zip(_INFO_KEYS, values, strict=True)) for values in zip(*columns, strict=True)]


class BatchedRewardShaping(VecEnvWrapper):
    """The training reward wrappers of ``evsafe.training.run.make_env`` for a whole batch:
    :class:`~evsafe.envs.EnergyCreditReward` (``+ price x sum(battery_delta_kwh)``) and then
    :class:`~evsafe.algos.CostPenaltyReward` (``- mu x cost``), with the same ``info`` entries
    (``raw_reward``, ``energy_credit_aud``). ``price`` / ``mu`` ``None`` leave that wrapper out."""

    def __init__(self, venv: VecEnv, price_aud_per_kwh: float | None = None, mu: float | None = None) -> None:
        super().__init__(venv)
        self.price_aud_per_kwh = None if price_aud_per_kwh is None else float(price_aud_per_kwh)
        self.mu = None if mu is None else float(mu)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        rewards = np.asarray(rewards, dtype=np.float64).copy()
        new_infos = []
        for k, info in enumerate(infos):
            raw = float(rewards[k])
            if self.price_aud_per_kwh is not None:
                credit = self.price_aud_per_kwh * float(np.sum(info["battery_delta_kwh"]))
                info = dict(info, raw_reward=float(info.get("raw_reward", raw)), energy_credit_aud=credit)
                rewards[k] = raw + credit
            if self.mu is not None:
                info = dict(info, raw_reward=float(info.get("raw_reward", rewards[k])))
                rewards[k] = float(rewards[k]) - self.mu * float(info["cost"])
            new_infos.append(info)
        return obs, rewards, dones, new_infos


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
    from stable_baselines3.common.vec_env import VecMonitor

    if config.safety_filter.enabled:
        raise ValueError("make_batched_training_env: the voltage safety filter is not supported by "
                         "BatchedEVChargingGrid; train behind it with single envs")
    venv: VecEnv = VecMonitor(BatchedEVChargingGrid(config.train.n_envs, config.env, scenarios=scenarios))
    price = config.train.energy_credit_aud_per_kwh if config.train.energy_credit_aud_per_kwh > 0 else None
    mu = float(config.algo_params()["cost_penalty_mu"]) if config.spec.penalised else None
    if price is not None or mu is not None:
        venv = BatchedRewardShaping(venv, price, mu)
    return venv
