"""The voltage safety filter: move any agent's charger powers onto the predicted voltage-safe set.

Every step, after the env's action mapping (:meth:`~evsafe.envs.EVChargingGridEnv.charger_request`)
and before the powers act, :class:`VoltageSafetyFilter` returns the charger powers closest to
the requested ones (least squares, kW) such that the predicted voltage of every bus lies in
``[V_lower + margin, V_upper - margin]``, solving the QP of :mod:`evsafe.safety.qp`:

* **Prediction.** LinDistFlow (eq. 11; the sensitivities of every bus voltage to each station's
  power, ``S``, p.u. per kW, are constant on a radial network) around the current step's base load
  and PV, plus a per-bus offset for what LinDistFlow neglects (the losses), taken as the AC-safe
  oracle does (:func:`~evsafe.baselines.oracle_lp.solve_oracle_day_ac`): the env's voltage minus
  the LinDistFlow voltage *of the same injections*. With ``ac_flows = 0`` that is the previous
  step's (the flow the env already ran; exact for the previous step's injections). With
  ``ac_flows = k >= 1`` (default :data:`DEFAULT_AC_FLOWS`) the filter also runs up to ``k`` exact AC
  power flows of its own per step (lightsim2grid, the judge's model, on a private copy): the first
  at the request (so a request is judged on its own exact voltages), then one at each filtered
  candidate, re-solving the QP with the offset taken there, the oracle's iteration within one
  step. A candidate whose own AC flow keeps every bus :data:`VERIFY_TOL_PU` inside
  ``[V_lower, V_upper]`` (except buses whose limit no powers in the box can meet) is *verified*;
  the verified candidate closest to the request is applied (the last candidate, flagged
  ``filter_verified=False``, if none is). Under ``voltage_model="lindistflow"`` the prediction is exact and no flow is
  run.
* **What the filter may change (the box).** It only curtails: a charging request ``r > 0`` may be
  lowered toward 0, a discharging (V2G) request ``r < 0`` raised toward 0; it never adds charging
  or V2G and never reverses a charger, so the powers always stay within the feasible interval of
  eqs. (1)-(5) (``0`` and the request both lie in it). With ``protect_demand`` (default) a charging
  request is never lowered below ``p_must`` (the least power that still lets the EV reach its
  target by charging at full power afterwards; :meth:`~evsafe.envs.EVChargingGridEnv.deadline_floor_kw`),
  or below the request where that is lower: the filter never turns demand that the request could
  still meet into demand that cannot be met, and under the deadline action modes the deadline
  guarantee (no reachable demand unmet) holds with the filter. Where a bus's limit could then
  only be met by cutting below ``p_must``, voltage safety gives way to the demand: the filter
  holds those chargers at ``p_must`` and minimises the remaining predicted violation
  (``info["filter_relaxed"]``). ``protect_demand=False`` lets voltage win: the floor is 0, demand
  may be left unmet (eq. 12's penalty in the reward), the limits hold wherever idling the chargers
  allows.
* **When the limits cannot be met** (the base load alone, or ``p_must``, violates), the QP
  minimises each bus's predicted violation (all lower-limit rows reach their least violation at
  the least consumption the box allows) and then the distance to the request; it never raises.

Use it as a wrapper (:class:`SafetyFilter`, so any SB3 algorithm trains and any policy is
evaluated with it unchanged), or call :meth:`VoltageSafetyFilter.filter_action` around a model's
``predict`` to get the safe powers of one step. ``info`` gains ``filter_active``,
``filter_shift_kw``, ``filter_v_min_predicted_pu``, ``filter_v_min_actual_pu`` and more
(:data:`FILTER_INFO_KEYS`). The margin's default and how it was chosen: docs/safety.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from evsafe.envs import physics
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.grid.voltage import LightSimAC, LinDistFlow
from evsafe.safety.qp import FilterQPResult, solve_filter_qp

#: Default voltage margin with AC flows (``ac_flows >= 1``), p.u.: the filter keeps the predicted
#: voltages within ``[V_lower + margin, V_upper - margin]`` (at least :data:`VERIFY_TOL_PU` inside)
#: and applies only candidates its own AC flow verifies. Chosen with :data:`DEFAULT_AC_FLOWS` on the
#: 60 train days of the stressed preset (``python experiments/calibrate_safety_filter.py``,
#: docs/safety.md): of the settings without an unforced violation, the least conservative.
DEFAULT_MARGIN_PU = 0.0
#: Default margin without AC flows (``ac_flows = 0``: the previous step's offset only, nothing
#: verified), p.u.; chosen the same way (smaller margins left unforced violations).
DEFAULT_MARGIN_NO_FLOWS_PU = 5e-3
#: Default most exact AC power flows the filter runs per step to correct its prediction
#: (docs/safety.md: measured on the train days).
DEFAULT_AC_FLOWS = 4
#: A candidate counts as verified when its own AC flow keeps every bus this far inside the limits,
#: p.u.: the env's strict comparisons then never see a touch of ``V_lower`` that the flow's Newton
#: tolerance (1e-10 p.u.) or another warm start could move across (the oracle's LP keeps 1e-7 too).
VERIFY_TOL_PU = 1e-7
#: A verified candidate within two margins plus this of a limit ends the iteration, p.u. (another
#: iteration could gain less than that: about 0.3 kW at the weakest bus of case33bw).
TIGHT_PU = 2e-5
#: Largest margin accepted, p.u. (half the default band of 0.1 p.u. would leave nothing).
MAX_MARGIN_PU = 0.04
#: Most AC flows per step accepted.
MAX_AC_FLOWS = 10

#: ``info`` keys the filter adds to every step (``filter_v_min_actual_pu`` comes from the env's
#: own power flow of the applied powers).
FILTER_INFO_KEYS: tuple[str, ...] = (
    "filter_active", "filter_shift_kw", "filter_v_min_predicted_pu", "filter_v_min_actual_pu",
    "filter_v_min_request_pu", "filter_relaxed", "filter_verified", "filter_ac_flows", "filter_at_demand_floor",
    "filter_converged",
)


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Settings of :class:`VoltageSafetyFilter` (the ``safety_filter:`` section of an experiment YAML).

    Attributes:
        enabled: apply the filter (in ``evsafe train`` / ``evaluate`` / ``baseline`` and
            :func:`evsafe.evaluate`); the other fields are its settings.
        margin_pu: the predicted voltages are kept within ``[V_lower + margin, V_upper - margin]``,
            p.u., in ``[0, 0.04]`` (at least :data:`VERIFY_TOL_PU` inside); ``None`` (default):
            :data:`DEFAULT_MARGIN_PU` with AC flows, :data:`DEFAULT_MARGIN_NO_FLOWS_PU` without
            (:attr:`margin_used_pu`).
        protect_demand: never curtail a charger below ``p_must`` (the deadline floor), so the filter
            never makes reachable demand unreachable; ``False``: voltage before demand.
        ac_flows: most exact AC power flows per step used to correct the LinDistFlow prediction
            (0: the previous step's offset only), an int in ``[0, 10]``.
    """

    enabled: bool = False
    margin_pu: float | None = None
    protect_demand: bool = True
    ac_flows: int = DEFAULT_AC_FLOWS

    def __post_init__(self) -> None:
        for name in ("enabled", "protect_demand"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"safety_filter.{name} must be true or false, got {getattr(self, name)!r}")
        m = self.margin_pu
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m)
                              or not 0.0 <= m <= MAX_MARGIN_PU):
            raise ValueError(f"safety_filter.margin_pu must be null or a number in [0, {MAX_MARGIN_PU}] p.u., got {m!r}")
        k = self.ac_flows
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= MAX_AC_FLOWS:
            raise ValueError(f"safety_filter.ac_flows must be an integer in [0, {MAX_AC_FLOWS}], got {k!r}")

    @property
    def margin_used_pu(self) -> float:
        """The margin in force, p.u.: ``margin_pu``, or its default for ``ac_flows`` when ``None``."""
        if self.margin_pu is not None:
            return float(self.margin_pu)
        return DEFAULT_MARGIN_PU if self.ac_flows > 0 else DEFAULT_MARGIN_NO_FLOWS_PU

    def replace(self, **changes: Any) -> SafetyFilterConfig:
        """A copy with ``changes``; unknown names raise ``ValueError`` naming them."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"safety_filter: unknown key(s) {unknown} (known: {sorted(known)})")
        return dataclasses.replace(self, **changes)


def filter_config(value: Any) -> SafetyFilterConfig | None:
    """A :class:`SafetyFilterConfig` from what the APIs accept, or ``None`` for no filter:
    ``None`` / ``False`` -> no filter; ``True`` -> the defaults; a mapping -> its fields (unknown
    keys rejected); a config -> itself if ``enabled``, else ``None``. A mapping or ``True`` means
    the filter is wanted, so ``enabled`` is set."""
    if value is None or value is False:
        return None
    if value is True:
        return SafetyFilterConfig(enabled=True)
    if isinstance(value, SafetyFilterConfig):
        return value if value.enabled else None
    if isinstance(value, dict):
        return SafetyFilterConfig(enabled=True).replace(**{k: v for k, v in value.items() if k != "enabled"})
    raise ValueError(f"safety_filter: expected true/false, a mapping of settings or a SafetyFilterConfig, "
                     f"got {type(value).__name__}")


class VoltageSafetyFilter:
    """The voltage safety filter of one :class:`~evsafe.envs.EVChargingGridEnv` (module docstring).

    Args:
        env: the env (or a wrapper around it) whose grid state the filter reads.
        config: :class:`SafetyFilterConfig` (default: the defaults); keyword ``fields`` override it.
        weights: optional weight ``w_i > 0`` per charger of the least-squares distance
            ``sum_i w_i (p_i - r_i)^2`` (default 1: plain least squares in kW).

    Raises:
        ValueError: a bad setting (named), ``weights`` of the wrong shape or not > 0.
    """

    def __init__(self, env: Any, config: SafetyFilterConfig | None = None, weights: np.ndarray | None = None,
                 **fields: Any) -> None:

        base = env.unwrapped
        self.env = base
        self.config = (config or SafetyFilterConfig()).replace(**fields) if fields else (config or SafetyFilterConfig())
        n_ch = base.n_chargers
        if weights is None:
            self.weights = None
        else:
            w = np.asarray(weights, dtype=np.float64)
            if w.shape != (n_ch,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise ValueError(f"VoltageSafetyFilter: weights must be {n_ch} finite numbers > 0, got shape {w.shape}")
            self.weights = w
        self._lin = LinDistFlow(base.network)
        #: sensitivity of each bus voltage to each station's net consumption, p.u. per kW, (n_bus, n_st)
        self.s_bus_pu_per_kw = self._lin.sensitivity_pu_per_kw @ base.layout.bus_placement_matrix(base.n_bus)
        rows = np.flatnonzero(np.any(self.s_bus_pu_per_kw != 0.0, axis=1))  # the slack bus has none
        # buses with identical sensitivities share one QP row (its tightest bounds)
        unique, inverse = np.unique(self.s_bus_pu_per_kw[rows], axis=0, return_inverse=True)
        inverse = np.asarray(inverse).reshape(-1)
        self._rows = rows
        self._s_rows = unique
        size = np.bincount(inverse)
        self._group = np.full((unique.shape[0], int(size.max())), rows.shape[0], dtype=np.int64)  # pad: sentinel
        fill = np.zeros(unique.shape[0], dtype=np.int64)
        for k, g in enumerate(inverse):
            self._group[g, fill[g]] = k
            fill[g] += 1
        self._bus_group = np.full(base.n_bus, -1, dtype=np.int64)
        self._bus_group[rows] = inverse
        self._trial = None
        if base.config.voltage_model != "lindistflow" and self.config.ac_flows > 0:
            self._trial = LightSimAC(base.network, tol_pu=base.config.ac_tol_pu)
        self._trial_schedule: Any = None  # the episode the private AC model last solved
        self._zeros_st = np.zeros(base.n_stations)

    # --------------------------------------------------------------------------------------
    def __call__(self, env: Any, request: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """The env hook (:attr:`EVChargingGridEnv.power_filter`): filter the mapped powers of
        ``request`` (:class:`~evsafe.envs.ev_charging_grid.ChargerRequest`) at the env's current step."""
        return self._filter(request.p_kw, request.p_must_kw)

    def filter_action(self, action: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The safe charger powers (kW, ``(n_chargers,)``) for ``action`` at the env's current step,
        and the filter's ``info`` (without ``filter_v_min_actual_pu``: nothing is stepped). The
        action goes through the env's own mapping first (its mode, granularity, eqs. 1-5).

        Raises:
            ValueError: an action of the wrong shape or with non-finite entries (named).
        """
        request = self.env.charger_request(action)
        return self(self.env, request)

    def filter_powers(self, request_kw: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """The safe charger powers (kW) for requested charger powers ``request_kw`` (kW,
        ``(n_chargers,)``, + charge / - discharge) at the env's current step; the request is first
        projected onto the feasible interval of eqs. (1)-(5), as the env does.

        Raises:
            ValueError: ``request_kw`` of the wrong shape or with non-finite entries (named).
        """
        env = self.env
        r = np.asarray(request_kw, dtype=np.float64)
        if r.shape != (env.n_chargers,):
            raise ValueError(f"VoltageSafetyFilter.filter_powers: request_kw must have shape ({env.n_chargers},), "
                             f"got {r.shape}")
        bad = np.flatnonzero(~np.isfinite(r))
        if bad.size:
            raise ValueError(f"VoltageSafetyFilter.filter_powers: request_kw is not finite at chargers "
                             f"{bad[:8].tolist()} (values {r[bad[:8]].tolist()})")
        if env.schedule is None or env.t >= env.n_steps:
            raise RuntimeError("VoltageSafetyFilter.filter_powers: the env has no current step (reset it)")
        lower, upper = self._bounds(env)
        return self._filter(np.minimum(np.maximum(r, lower), upper), None)

    # --------------------------------------------------------------------------------------
    @staticmethod
    def _bounds(env: Any) -> tuple[np.ndarray, np.ndarray]:
        sch, t = env.schedule, env.t
        return physics.feasible_power_bounds_kw(
            env.energy_kwh, sch.e_min_kwh[t], sch.e_max_kwh[t], sch.eta_ch[t], sch.eta_dis[t], sch.connected[t],
            env.layout.charge_kw, env.layout.discharge_kw, env.dt_h)

    def box_kw(self, request_kw: np.ndarray, p_must_kw: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The interval the filter may move each charger in, kW: ``[min(r, p_must), r]`` for a
        charging request ``r >= 0`` (``[0, r]`` without ``protect_demand``, i.e. ``p_must_kw=None``)
        and ``[r, 0]`` for a discharging one (module docstring)."""
        r = request_kw
        floor = np.zeros_like(r) if p_must_kw is None else np.minimum(r, np.maximum(p_must_kw, 0.0))
        return np.where(r >= 0.0, floor, r), np.maximum(r, 0.0)

    def _voltage_parts(self, env: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(v_zero, gap_prev)``, p.u., ``(n_bus,)``: the LinDistFlow voltages at the current step
        with every charger idle (base load and PV), and the previous flow's env-minus-LinDistFlow gap."""
        t = env.t
        v_zero = self._lin.voltages(*env.bus_injections(-env.scenario.pv_kw[t], t))
        if env.last_flow is None:
            return v_zero, np.zeros(env.n_bus)
        net_prev, t_prev = env.last_flow
        return v_zero, env.voltages_pu - self._lin.voltages(*env.bus_injections(net_prev, t_prev))

    def _trial_voltages(self, env: Any, p_kw: np.ndarray) -> np.ndarray:
        """Exact AC voltages of the step with charger powers ``p_kw``, p.u., on the private model."""
        if self._trial_schedule is not env.schedule:  # a new episode (reset builds a new schedule)
            self._trial.reset()  # deterministic days: a flat start at every episode
            self._trial_schedule = env.schedule
        net = self._station_sum(env, p_kw) - env.scenario.pv_kw[env.t]
        return self._trial.voltages(*env.bus_injections(net, env.t))

    @staticmethod
    def _station_sum(env: Any, p_kw: np.ndarray) -> np.ndarray:
        return np.bincount(env.layout.station, weights=p_kw, minlength=env.n_stations)

    def _solve(self, env: Any, r: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               v_fixed: np.ndarray) -> tuple[FilterQPResult, np.ndarray]:
        """The QP with predicted voltages ``v_fixed + S N`` (``N``: the stations' charger kW), and
        which buses' limits it had to relax (bool, ``(n_bus,)``)."""
        cfg = env.config
        m = self.band_margin_pu
        lower_bus = np.append(cfg.v_lower + m - v_fixed[self._rows], -np.inf)  # last entry: the padding sentinel
        upper_bus = np.append(cfg.v_upper - m - v_fixed[self._rows], np.inf)
        lower = lower_bus[self._group].max(axis=1)
        upper = upper_bus[self._group].min(axis=1)
        res = solve_filter_qp(r, lo, hi, env.layout.station, env.n_stations, self._s_rows, lower, upper,
                              weights=self.weights, validate=False)
        relaxed_bus = np.zeros(env.n_bus, dtype=bool)
        if res.relaxed:
            relaxed_group = (res.lower_pu < lower - 1e-12) | (res.upper_pu > upper + 1e-12)
            relaxed_bus[self._rows] = relaxed_group[self._bus_group[self._rows]]
        return res, relaxed_bus

    def _filter(self, r: np.ndarray, p_must: np.ndarray | None) -> tuple[np.ndarray, dict[str, Any]]:
        """Filter requested powers ``r`` (kW, within eqs. 1-5) at the env's current step;
        ``p_must``: the deadline floor when the mapping computed it (else computed here if needed)."""
        env = self.env
        cfg = env.config
        v_zero, offset = self._voltage_parts(env)
        s = self.s_bus_pu_per_kw
        n_req = self._station_sum(env, r)
        v_lin_req = v_zero + s @ n_req
        v_req = v_lin_req + offset  # predicted with the previous step's offset
        flows = 0
        budget = self.config.ac_flows if self._trial is not None else 0
        if budget:
            v_req = self._trial_voltages(env, r)  # the request's own exact voltages
            offset = v_req - v_lin_req
            flows = 1
        m = self.band_margin_pu
        v_rows = v_req[self._rows]
        if np.all(v_rows >= cfg.v_lower + m) and np.all(v_rows <= cfg.v_upper - m):  # safe: unchanged
            v_min = float(v_req.min())
            return r, {"filter_active": False, "filter_shift_kw": 0.0, "filter_v_min_predicted_pu": v_min,
                       "filter_v_min_request_pu": v_min, "filter_relaxed": False,
                       "filter_verified": True if flows else None, "filter_ac_flows": flows,
                       "filter_at_demand_floor": 0, "filter_converged": True}
        if self.config.protect_demand and p_must is None:
            p_must = env.deadline_floor_kw()
        lo, hi = self.box_kw(r, p_must if self.config.protect_demand else None)
        res, relaxed_bus = self._solve(env, r, lo, hi, v_zero + offset)
        p, used_offset, verified = res.p_kw, offset, (True if flows else None)
        if res.changed and budget:
            # the oracle's iteration within the step: AC flow of the candidate, offset taken
            # there, QP again; the verified candidate nearest to the request is applied
            best: tuple[float, np.ndarray, FilterQPResult, np.ndarray] | None = None
            cand, cand_res, cand_relaxed = res.p_kw, res, relaxed_bus
            while flows < budget:
                v_ac = self._trial_voltages(env, cand)
                flows += 1
                if self._verified(v_ac, cand_relaxed, cfg):
                    shift = float(np.abs(cand - r).sum())
                    if best is None or shift < best[0]:
                        best = (shift, cand, cand_res, offset)
                    if self._tight(v_ac, cand_relaxed, cfg):
                        break  # within two margins of a limit: another iteration would gain less than a margin
                if flows >= budget:
                    break
                offset = v_ac - (v_zero + s @ self._station_sum(env, cand))
                nxt, nxt_relaxed = self._solve(env, r, lo, hi, v_zero + offset)
                if np.array_equal(nxt.p_kw, cand):
                    break
                cand, cand_res, cand_relaxed = nxt.p_kw, nxt, nxt_relaxed
            if best is not None:
                _, p, res, used_offset = best
                verified = True
            else:
                p, res, used_offset, verified = cand, cand_res, offset, False
        v_pred = v_zero + used_offset + s @ self._station_sum(env, p)
        shift = np.abs(p - r)
        at_floor = 0  # chargers held at a positive deadline floor: the filter may not curtail them further
        if self.config.protect_demand and np.any(shift > 0.0):
            at_floor = int(np.count_nonzero((p <= lo) & (lo > 0.0)))
        info = {
            "filter_active": bool(np.any(shift > 0.0)),
            "filter_shift_kw": float(shift.sum()),
            "filter_v_min_predicted_pu": float(v_pred.min()),
            "filter_v_min_request_pu": float(v_req.min()),
            "filter_relaxed": bool(res.relaxed),
            "filter_verified": verified,
            "filter_ac_flows": flows,
            "filter_at_demand_floor": at_floor,
            "filter_converged": bool(res.converged),
        }
        return p, info

    def _tight(self, v_ac: np.ndarray, relaxed_bus: np.ndarray, cfg: Any) -> bool:
        """Some bus whose limit the QP kept (not relaxed) is within two margins plus :data:`TIGHT_PU`
        of it under AC: the candidate is about as close to the limits as its plan allows."""
        keep = ~relaxed_bus
        keep[self._bus_group < 0] = False  # the slack bus
        if not keep.any():
            return True
        v = v_ac[keep]
        headroom = min(float(v.min()) - cfg.v_lower, cfg.v_upper - float(v.max()))
        return headroom <= 2.0 * self.band_margin_pu + TIGHT_PU

    @property
    def band_margin_pu(self) -> float:
        """The margin the QP keeps inside the limits, p.u.: the configured one
        (:attr:`SafetyFilterConfig.margin_used_pu`), at least :data:`VERIFY_TOL_PU`."""
        return max(self.config.margin_used_pu, VERIFY_TOL_PU)

    @staticmethod
    def _verified(v_ac: np.ndarray, relaxed_bus: np.ndarray, cfg: Any) -> bool:
        """The candidate's AC voltages keep every bus within ``[V_lower, V_upper]`` with
        :data:`VERIFY_TOL_PU` to spare, except buses whose limits the QP had to relax (no powers in
        the box meet them)."""
        ok = (v_ac >= cfg.v_lower + VERIFY_TOL_PU) & (v_ac <= cfg.v_upper - VERIFY_TOL_PU)
        return bool(np.all(ok | relaxed_bus))


class SafetyFilter(gym.Wrapper):
    """Gymnasium wrapper: every ``step`` of the wrapped :class:`~evsafe.envs.EVChargingGridEnv`
    applies :class:`VoltageSafetyFilter` to the charger powers of the action mapping before they act.

    The filter acts on powers, not actions: under ``action_granularity="station"`` or the deadline
    mappings a filtered power vector is generally no action of the agent's action space, so this is
    a :class:`gymnasium.Wrapper` that installs the filter as the env's ``power_filter`` hook rather
    than an ``ActionWrapper``. The agent's action, observation and reward interfaces are unchanged,
    so SB3 algorithms train on it as on the bare env; ``info`` gains :data:`FILTER_INFO_KEYS`.

    Args:
        env: an :class:`EVChargingGridEnv` or a wrapper around one (not already filtered).
        config: :class:`SafetyFilterConfig` (``enabled`` is not consulted here: wrapping applies it);
            keyword ``fields`` override it.
        weights: optional per-charger weights of the least-squares distance.

    Raises:
        ValueError: ``env`` is not an ``EVChargingGridEnv``, already has a filter, or a bad setting.
    """

    def __init__(self, env: gym.Env, config: SafetyFilterConfig | None = None, weights: np.ndarray | None = None,
                 **fields: Any) -> None:

        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, EVChargingGridEnv):
            raise ValueError(f"SafetyFilter: wraps an EVChargingGridEnv, got {type(base).__name__}")
        if base.power_filter is not None:
            raise ValueError("SafetyFilter: the env already has a power filter")
        self.filter = VoltageSafetyFilter(base, config, weights=weights, **fields)
        base.power_filter = self.filter

    def close(self) -> None:
        self.env.unwrapped.power_filter = None
        super().close()


__all__ = ["DEFAULT_AC_FLOWS", "DEFAULT_MARGIN_NO_FLOWS_PU", "DEFAULT_MARGIN_PU", "FILTER_INFO_KEYS", "VERIFY_TOL_PU", "SafetyFilter", "SafetyFilterConfig",
           "VoltageSafetyFilter", "filter_config"]
