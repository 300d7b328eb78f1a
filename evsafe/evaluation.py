"""Evaluation: run a policy over every test day and report the paper's Table I metrics.

:func:`evaluate` runs any policy over the days of a split (same days, same order for every
policy) and returns an :class:`EvaluationResult`: one row per day plus a summary. Metrics
per day, all summed from the env's ``info`` (so every policy is scored by the same code):

``cost_aud``
    the eq. (13) objective: energy cost + battery degradation + unmet-demand penalty, AUD
    (``= -reward_aud``); the oracle's cost is a lower bound of this number.
``energy_cost_aud``, ``degradation_cost_aud``, ``unmet_penalty_aud``
    its three terms, AUD.
``unfinished_kwh``
    UD of Table I: demand not met at departure, kWh (eq. 12 / sigma).
``vvn``, ``vva_pu``
    VVN and VVA of Table I (eqs. 14-15) summed over buses and steps (count; p.u.), under the
    evaluation's voltage model: exact AC (``"ac"``) by default, the judge of every table.
``vvn_lindistflow``, ``vva_lindistflow``
    the same under the paper's LinDistFlow (eq. 11) for the same bus injections
    (:meth:`~evsafe.envs.EVChargingGridEnv.bus_injections`), beside the judge's numbers.
``safety_cost``
    sum of ``info["cost"]`` (eq. 16 with the env's beta).
``reward_aud``
    sum of rewards, AUD.
``bought_kwh``, ``sold_kwh``, ``traded_kwh``
    energy bought from / sold to the grid, and matched between stations, kWh.
``pv_kwh``, ``pv_used_kwh``
    PV generated, and PV consumed by the station's own chargers in the same step
    (``sum min(PV, EV charging power) dt``), kWh.
``clipped_kwh``
    requested charger energy the env removed to keep eqs. (1)-(5) feasible, kWh.
``turned_away``
    EVs of the day that found no free charger (not controllable, reported for context).
``filter_steps``, ``filter_shift_kwh``
    with a safety filter (``safety_filter=``, :mod:`evsafe.safety`): the steps at which it changed
    the requested charger powers, and the energy it moved, ``sum |requested - applied| dt`` (kWh);
    0 without one.

A policy can be an SB3 model (deterministic ``predict``), any callable ``obs -> action``, a
precomputed action schedule (array ``(n_days, n_steps, n_actions)``), or a
:class:`DayPolicy` (an object with ``begin_day(env)`` and ``act(obs)``, e.g. the reference
policies of :mod:`evsafe.baselines`, which may read the env's state).

``progress=True`` shows a progress bar over the days on stderr (tqdm; the CLI turns it on,
the Python API leaves it off by default).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pandas as pd
from tqdm import tqdm

from evsafe import atomic
from evsafe.baselines import REFERENCE_POLICY_NAMES, reference_policy
from evsafe.envs import physics
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.grid.voltage import LinDistFlow
from evsafe.safety import SafetyFilter, filter_config

#: Day-row metric columns, in report order.
DAY_METRICS: tuple[str, ...] = (
    "cost_aud", "energy_cost_aud", "degradation_cost_aud", "unmet_penalty_aud", "unfinished_kwh",
    "vvn", "vva_pu", "vvn_lindistflow", "vva_lindistflow", "safety_cost", "reward_aud", "bought_kwh", "sold_kwh", "traded_kwh",
    "pv_kwh", "pv_used_kwh", "clipped_kwh", "turned_away", "filter_steps", "filter_shift_kwh",
)


@runtime_checkable
class DayPolicy(Protocol):
    """A policy told which day it plays (reference policies may plan the whole day)."""

    def begin_day(self, env: Any) -> None:
        """Called after every ``reset``; ``env`` is the unwrapped :class:`EVChargingGridEnv`."""
    def act(self, obs: np.ndarray) -> np.ndarray:
        """The action of the current step, shape ``(n_chargers + n_stations,)``."""


@dataclass
class EvaluationResult:
    """Per-day metrics of one policy.

    Attributes:
        days: one row per evaluated day (index: position in the split), columns ``day`` (name)
            and :data:`DAY_METRICS`.
        steps: per-step traces (``record_steps=True``), else ``None``: one row per (day, step)
            with prices, per-station PV / net power / grid exchange (kW) and VVN, VVA, cost.
        voltages: bus voltages (p.u.) per day and step, shape ``(n_days, n_steps, n_bus)``,
            when ``record_steps=True``.
        voltage_model: the voltage model the metrics were computed under.
    """

    days: pd.DataFrame
    voltage_model: str
    steps: pd.DataFrame | None = None
    voltages: np.ndarray | None = None

    @property
    def totals(self) -> pd.Series:
        """Metrics summed over the evaluated days (the Table I numbers)."""
        return self.days[list(DAY_METRICS)].sum()

    @property
    def summary(self) -> pd.DataFrame:
        """Rows ``total``, ``mean`` and ``std`` (sample std over days) of every metric."""
        d = self.days[list(DAY_METRICS)]
        return pd.DataFrame({"total": d.sum(), "mean": d.mean(), "std": d.std(ddof=1) if len(d) > 1 else 0.0}).T

    def to_markdown(self, name: str = "policy") -> str:
        """Table I layout for this policy (totals over the days)."""
        t = self.totals
        return ("| Policy | Cost (AUD) | UD (kWh) | VVN | VVA (p.u.) | VVN LinDistFlow | VVA LinDistFlow (p.u.) "
                "| Days | Voltage model |\n"
                "|---|---|---|---|---|---|---|---|---|\n"
                f"| {name} | {t['cost_aud']:.1f} | {t['unfinished_kwh']:.1f} | {t['vvn']:.0f} | "
                f"{t['vva_pu']:.3f} | {t['vvn_lindistflow']:.0f} | {t['vva_lindistflow']:.3f} | {len(self.days)} | "
                f"{self.voltage_model} |")

    def write(self, out_dir: str | Path, name: str = "policy") -> Path:
        """Write ``days.csv``, ``summary.csv`` and ``table.md`` (and ``steps.csv``) into ``out_dir``, each atomically."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_with(out / "days.csv", lambda tmp: self.days.to_csv(tmp, index_label="day_index"))
        atomic.write_with(out / "summary.csv", lambda tmp: self.summary.to_csv(tmp, index_label="statistic"))
        atomic.write_text(out / "table.md", self.to_markdown(name) + "\n")
        if self.steps is not None:
            steps = self.steps
            atomic.write_with(out / "steps.csv", lambda tmp: steps.to_csv(tmp, index=False))
        if self.voltages is not None:
            voltages = self.voltages
            atomic.write_with(out / "voltages.npy", lambda tmp: np.save(tmp, voltages))
        return out


def _as_day_policy(policy: Any, n_days: int) -> DayPolicy:
    if isinstance(policy, DayPolicy):
        return policy
    if hasattr(policy, "predict"):
        return _PredictPolicy(policy)
    if isinstance(policy, np.ndarray):
        if policy.ndim != 3 or policy.shape[0] != n_days:
            raise ValueError(f"policy: an action schedule must have shape (n_days={n_days}, n_steps, n_actions), "
                             f"got {policy.shape}")
        return _SchedulePolicy(policy)
    if callable(policy):
        return _CallablePolicy(policy)
    raise ValueError(f"policy: expected an SB3 model, a callable, an action schedule or a DayPolicy, "
                     f"got {type(policy).__name__}")


class _PredictPolicy:
    def __init__(self, model: Any):
        self.model = model

    def begin_day(self, env: Any) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(obs, deterministic=True)
        return action


class _CallablePolicy:
    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]):
        self.fn = fn

    def begin_day(self, env: Any) -> None:
        pass

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.fn(obs)


class _SchedulePolicy:
    def __init__(self, schedule: np.ndarray):
        self.schedule = schedule
        self._day = -1
        self._env = None

    def begin_day(self, env: Any) -> None:
        self._day += 1
        self._env = env

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.schedule[self._day, self._env.t]


#: The voltage model every evaluation judges safety with unless told otherwise.
JUDGE_VOLTAGE_MODEL = "ac"


def make_eval_env(scenarios: Any = None, voltage_model: str | None = JUDGE_VOLTAGE_MODEL, **env_kwargs: Any):
    """An :class:`EVChargingGridEnv` for evaluation (``voltage_model`` overrides the config's;
    default exact AC, ``None`` keeps the config's)."""
    if voltage_model is not None:
        env_kwargs["voltage_model"] = voltage_model
    return EVChargingGridEnv(scenarios=scenarios, **env_kwargs)


def evaluate(policy: Any, scenarios: Any = None, split: str = "test", voltage_model: str | None = JUDGE_VOLTAGE_MODEL,
             days: Sequence[int] | None = None, record_steps: bool = False, env: Any = None,
             progress: bool = False, safety_filter: Any = None, **env_kwargs: Any) -> EvaluationResult:
    """Run ``policy`` over the days of ``split`` in order and collect the metrics.

    Args:
        policy: SB3 model, callable ``obs -> action``, action schedule, or :class:`DayPolicy`.
        scenarios: a :class:`~evsafe.data.ScenarioSet` (``None``: the env's default).
        split: ``"test"`` (default) or ``"train"``.
        voltage_model: judge under this voltage model: exact AC (``"ac"``) by default, whatever
            the policy trained under; ``None`` keeps the env config's. LinDistFlow's VVN / VVA of
            the same injections are reported beside it (``vvn_lindistflow``, ``vva_lindistflow``).
        days: positions in the split (default: all, in order).
        record_steps: also keep per-step traces and voltages (for plots).
        env: an existing env to evaluate in (then ``scenarios``/``env_kwargs``/``voltage_model``
            are not used: the env's own voltage model judges).
        progress: show a progress bar over the days on stderr (off by default).
        safety_filter: run the policy behind the voltage safety filter (:class:`evsafe.safety.SafetyFilter`):
            ``True`` (default settings), a mapping of :class:`~evsafe.safety.SafetyFilterConfig`
            fields or a config (used when its ``enabled`` is true); ``None`` / ``False``: none. An
            ``env`` given here gets the filter for the evaluation only.
        **env_kwargs: :class:`~evsafe.envs.EVChargingGridConfig` fields.
    """

    env = env if env is not None else make_eval_env(scenarios, voltage_model, **env_kwargs)
    flt = filter_config(safety_filter)
    if flt is None:
        return _evaluate(policy, env, split, days, record_steps, progress)
    wrapped = SafetyFilter(env, flt)
    try:
        return _evaluate(policy, wrapped, split, days, record_steps, progress)
    finally:
        env.unwrapped.power_filter = None  # the filter was for this evaluation only


def _evaluate(policy: Any, env: Any, split: str, days: Sequence[int] | None, record_steps: bool,
              progress: bool) -> EvaluationResult:
    base = env.unwrapped
    all_days = base.scenarios.days(split)
    day_list = list(range(len(all_days))) if days is None else list(days)
    pol = _as_day_policy(policy, len(day_list))

    lin = LinDistFlow(base.network)  # the paper's model, beside the judge
    v_lo, v_hi = base.config.v_lower, base.config.v_upper
    rows, step_rows, volts = [], [], []
    for day in _progress(day_list, f"{split} days ({base.config.voltage_model})", progress):
        obs, _ = env.reset(options={"split": split, "day": day})
        pol.begin_day(base)
        scenario = base.scenario
        dt = scenario.dt_h
        acc = dict.fromkeys(DAY_METRICS, 0.0)
        day_volts = []
        done = False
        while not done:
            action = np.asarray(pol.act(obs), dtype=np.float64)
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            raw_reward = float(info.get("raw_reward", reward))
            acc["reward_aud"] += raw_reward
            acc["energy_cost_aud"] += info["energy_cost"]
            acc["degradation_cost_aud"] += info["degradation_cost"]
            acc["unmet_penalty_aud"] += info["unmet_penalty"]
            acc["unfinished_kwh"] += info["unmet_kwh"]
            acc["vvn"] += info["vvn"]
            acc["vva_pu"] += info["vva"]
            v_lin = lin.voltages(*base.bus_injections(info["station_net_kw"], info["step"]))
            acc["vvn_lindistflow"] += physics.voltage_violation_number(v_lin, v_lo, v_hi)
            acc["vva_lindistflow"] += physics.voltage_violation_amount(v_lin, v_lo, v_hi)
            acc["safety_cost"] += info["cost"]
            acc["bought_kwh"] += float(np.sum(info["grid_import_kw"])) * dt
            acc["sold_kwh"] += float(np.sum(info["grid_export_kw"])) * dt
            acc["traded_kwh"] += info["trade_kwh"]
            pv = np.asarray(info["pv_kw"])
            acc["pv_kwh"] += float(pv.sum()) * dt
            acc["pv_used_kwh"] += float(np.minimum(pv, np.maximum(info["ev_kw"], 0.0)).sum()) * dt
            acc["clipped_kwh"] += info["clipped_kw"] * dt
            if "filter_active" in info:
                acc["filter_steps"] += float(info["filter_active"])
                acc["filter_shift_kwh"] += info["filter_shift_kw"] * dt
            if record_steps:
                step_rows.append(_step_row(day, info, dt))
                day_volts.append(np.asarray(info["voltages"], dtype=float))
        acc["cost_aud"] = acc["energy_cost_aud"] + acc["degradation_cost_aud"] + acc["unmet_penalty_aud"]
        acc["turned_away"] = float(len(scenario.turned_away))
        rows.append({"day": scenario.name, **acc})
        if record_steps:
            volts.append(np.stack(day_volts))
    frame = pd.DataFrame(rows, index=pd.Index(day_list, name="day_index"))
    model_name = base.config.voltage_model
    return EvaluationResult(
        days=frame, voltage_model=model_name,
        steps=pd.DataFrame(step_rows) if record_steps else None,
        voltages=np.stack(volts) if record_steps else None,
    )


def _progress(days: list[int], desc: str, enabled: bool):
    """``days``, with a tqdm bar on stderr when ``enabled`` (else it prints nothing)."""
    return tqdm(days, desc=desc, unit="day", disable=not enabled, file=sys.stderr, dynamic_ncols=True)


def _step_row(day: int, info: dict[str, Any], dt: float) -> dict[str, Any]:
    row: dict[str, Any] = {"day_index": day, "step": int(info["step"]), "hour": info["step"] * dt,
                           "buy_aud_per_kwh": info["buy_aud_per_kwh"], "sell_aud_per_kwh": info["sell_aud_per_kwh"],
                           "vvn": info["vvn"], "vva_pu": info["vva"], "cost": info["cost"]}
    for key in ("pv_kw", "ev_kw", "station_net_kw", "grid_import_kw", "grid_export_kw", "trade_kw"):
        for s, value in enumerate(np.asarray(info[key], dtype=float)):
            row[f"{key}_s{s}"] = value
    for key in STEP_FILTER_KEYS:  # behind the safety filter: what it did at this step
        if key in info:
            row[key] = info[key]
    return row


#: Safety-filter ``info`` keys kept in the per-step rows of a filtered evaluation
#: (:class:`evsafe.safety.SafetyFilter`: it changed the request; the demand floor made it relax
#: the limits; its applied candidate passed its own AC flow).
STEP_FILTER_KEYS: tuple[str, ...] = ("filter_active", "filter_relaxed", "filter_verified")


# --- run folders and reference policies (used by the CLI and the sweep) ------------------------

#: Names :func:`baseline_policy` accepts (``oracle``: AC-safe; ``oracle_lindistflow``: the
#: paper's LinDistFlow-safe LP; ``oracle_unconstrained``: no voltage limits, the cost floor).
BASELINE_POLICIES: tuple[str, ...] = REFERENCE_POLICY_NAMES


def baseline_policy(name: str):
    """The reference policy called ``name`` (one of :data:`BASELINE_POLICIES`; :func:`evsafe.baselines.reference_policy`)."""
    return reference_policy(name)
