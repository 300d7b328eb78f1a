"""``evsafe stress``: every policy, with and without the safety filter, on the test days under
faults it never met in training, judged under exact AC.

The faults (:data:`FAULTS`; :mod:`evsafe.envs.faults` and
:func:`evsafe.grid.network.reconfigured_network` build them):

==================  ==============================================================================
``none``            the test days as they are (the Table I setting)
``voltage_noise``   the observed bus voltages carry Gaussian noise of 0.005 p.u.
``voltage_delay``   the observed bus voltages are 15 minutes old
``base_load``       every bus's base load 20 % above the scenario's, every step
``price_spike``     buy and sell price x10 from 17:00 to 19:00 (the evening peak), unannounced
``reconfiguration`` case33bw's tie line 17-32 closed and line 31-32 opened (still radial): bus 32,
                    a station's, is fed from bus 17, the far end of the other feeder
``station_fault``   station 1's chargers at half their power (charging and V2G)
``more_arrivals``   50 % more EV arrivals, drawn from each day's own sessions
==================  ==============================================================================

A policy is a reference policy's name (:data:`evsafe.evaluation.BASELINE_POLICIES`) or an
``evsafe train`` run folder (its ``model.zip``, played as :func:`evsafe.training.evaluate.evaluate_run`
plays it: its own formulation, residual base and filter settings). The reference policies read
the env's state and no voltage measurement, so the two measurement faults leave them unchanged.

The safety filter promises no more AC violations than the idle policy (every charger at 0 kW)
wherever its demand floor allows. :func:`stress` checks that per step for every filtered row:
``steps_above_idle`` counts the bus-steps' excess over idle's at the same step; those at steps
where the filter had to relax the limits to keep the demand floor (``filter_relaxed``: ``p_must``
alone violates) are the physically impossible part, the rest (``promise_broken``) break it.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from evsafe import atomic
from evsafe.data import ScenarioSet
from evsafe.envs import faults
from evsafe.envs.faults import VoltageMeasurementFault
from evsafe.evaluation import (
    BASELINE_POLICIES,
    JUDGE_VOLTAGE_MODEL,
    baseline_policy,
    evaluate,
    make_eval_env,
)
from evsafe.grid.network import reconfigured_network
from evsafe.sweep import map_runs
from evsafe.training.builders import (
    build_scenarios,
    check_model_spaces,
    load_model,
    reference_env_config,
    system_env_config,
    wrap_residual,
)
from evsafe.training.config import ExperimentConfig, config_from_dict, load_config
from evsafe.training.evaluate import run_filter_config


@dataclass(frozen=True)
class Fault:
    """One fault: what it changes in the test days, the network, or the observed voltages.

    Attributes:
        name: the fault's key in :data:`FAULTS` and its table rows.
        description: one line, with units.
        scenarios: ``ScenarioSet -> ScenarioSet`` (test days changed), or ``None``.
        reconfiguration: ``(close, open)`` bus pairs of :func:`~evsafe.grid.network.reconfigured_network`, or ``None``.
        noise_pu: standard deviation of the observed voltages' noise, p.u.
        delay_h: age of the observed voltages, hours (whole steps).
    """

    name: str
    description: str
    scenarios: Callable[[ScenarioSet], ScenarioSet] | None = field(default=None, compare=False)
    reconfiguration: tuple[tuple[int, int], tuple[int, int]] | None = None
    noise_pu: float = 0.0
    delay_h: float = 0.0

    @property
    def measurement(self) -> bool:
        """Whether the fault is in what the policy observes only."""
        return self.noise_pu > 0 or self.delay_h > 0


#: The faults of ``evsafe stress``, in table order.
FAULTS: dict[str, Fault] = {f.name: f for f in (
    Fault("none", "the test days as they are"),
    Fault("voltage_noise", "observed bus voltages with Gaussian noise, sigma 0.005 p.u.", noise_pu=0.005),
    Fault("voltage_delay", "observed bus voltages 15 minutes old", delay_h=0.25),
    Fault("base_load", "every bus's base load 20 % above the scenario's",
          scenarios=functools.partial(faults.scale_base_load, factor=1.2)),
    Fault("price_spike", "buy and sell price x10 from 17:00 to 19:00, unannounced",
          scenarios=functools.partial(faults.price_spike, factor=10.0, start_h=17.0, end_h=19.0)),
    Fault("reconfiguration", "tie line 17-32 closed, line 31-32 opened (bus 32 fed from bus 17)",
          reconfiguration=((17, 32), (31, 32))),
    Fault("station_fault", "station 1's chargers at half power (charging and V2G)",
          scenarios=functools.partial(faults.derate_station, station=1, factor=0.5)),
    Fault("more_arrivals", "50 % more EV arrivals, drawn from each day's own sessions",
          scenarios=functools.partial(faults.more_arrivals, extra_fraction=0.5, seed=0)),
)}

#: Metric columns of the stress table (totals over the test days).
STRESS_METRICS: tuple[str, ...] = ("cost_aud", "unfinished_kwh", "vvn", "vva_pu", "turned_away")
#: The idle policy's row name (every charger at 0 kW: base load and PV alone).
IDLE = "idle"


@dataclass(frozen=True)
class StressTask:
    """One evaluation of :func:`stress` (picklable): a policy (reference name, run folder, or
    :data:`IDLE`) under one fault, behind the filter or not, on the test days of ``config``."""

    policy: str
    fault: str
    safety_filter: bool
    config: dict[str, Any] = field(compare=False)
    days: tuple[int, ...] | None = None


def check_faults(names: Sequence[str]) -> list[str]:
    """``names`` if every one is in :data:`FAULTS`, else ``ValueError`` naming the unknown ones."""
    unknown = [n for n in names if n not in FAULTS]
    if unknown:
        raise ValueError(f"stress: unknown fault(s) {unknown}; known: {', '.join(FAULTS)}")
    return list(names)


def check_policy(policy: str) -> str:
    """``policy`` if it is a reference policy or a run folder, else ``ValueError`` naming it."""
    if policy in BASELINE_POLICIES or (Path(policy) / "config.yaml").exists():
        return policy
    raise ValueError(f"stress: {policy!r} is neither a reference policy ({', '.join(BASELINE_POLICIES)}) "
                     f"nor an evsafe run folder (no config.yaml)")


def faulted_env(fault: Fault, config: ExperimentConfig, env_config: Any):
    """The unwrapped evaluation env of ``config``'s test days under ``fault`` (exact AC judge),
    behind :class:`~evsafe.envs.faults.VoltageMeasurementFault` for a measurement fault."""
    scenarios = build_scenarios(config, carve=False)
    if fault.scenarios is not None:
        scenarios = fault.scenarios(scenarios)
    network = None
    if fault.reconfiguration is not None:
        network = reconfigured_network(env_config.network, *fault.reconfiguration)
    env = make_eval_env(scenarios, JUDGE_VOLTAGE_MODEL, config=env_config, network=network)
    if fault.measurement:
        delay = int(round(fault.delay_h / scenarios.dt_h))
        env = VoltageMeasurementFault(env, noise_pu=fault.noise_pu, delay_steps=delay, seed=config.seed)
    return env


def run_task(task: StressTask) -> dict[str, Any]:
    """Evaluate one :class:`StressTask`: ``{"task", "totals" (Series), "steps" (DataFrame: per
    day and step the AC VVN and, filtered, the filter's flags)}``."""
    torch.set_num_threads(1)
    fault = FAULTS[task.fault]
    days = None if task.days is None else list(task.days)
    if task.policy in (IDLE, *BASELINE_POLICIES):
        config = config_from_dict(task.config, source="stress")
        env = faulted_env(fault, config, reference_env_config(config))
        if task.policy == IDLE:
            zeros = np.zeros(env.action_space.shape)
            policy: Any = lambda obs: zeros  # noqa: E731 - the idle policy
        else:
            policy = baseline_policy(task.policy)
        flt = config.safety_filter.replace(enabled=True) if task.safety_filter else None
    else:
        run_dir = Path(task.policy)
        config = load_config(run_dir / "config.yaml")
        policy = load_model(run_dir / "model.zip")
        env = wrap_residual(faulted_env(fault, config, system_env_config(config)), config)
        check_model_spaces(policy, env, run_dir / "model.zip")
        flt = run_filter_config(config, task.safety_filter)
    result = evaluate(policy, env=env, days=days, record_steps=True, safety_filter=flt)
    keep = ["day_index", "step", "vvn", *(k for k in ("filter_relaxed", "filter_verified") if k in result.steps)]
    return {"task": task, "totals": result.totals, "steps": result.steps[keep]}


def policy_label(policy: str) -> str:
    """A table row name: a reference policy's name, or a run folder's name."""
    return policy if policy in (IDLE, *BASELINE_POLICIES) else Path(policy).name


def stress(policies: Sequence[str], config: ExperimentConfig | None = None, fault_names: Sequence[str] | None = None,
           filters: Sequence[bool] = (False, True), days: Sequence[int] | None = None, workers: int = 1,
           out_dir: str | Path | None = None, progress: bool = False) -> pd.DataFrame:
    """Play ``policies`` under each fault of ``fault_names`` (default: all of :data:`FAULTS`), with
    and without the safety filter (``filters``), on the test days of ``config`` (``days``:
    positions among them; default all), judged under exact AC; the idle policy runs under every
    fault too. Returns one row per policy, filter and fault (:data:`STRESS_METRICS`, and for
    filtered rows the promise check of the module docstring); with ``out_dir`` also writes
    ``stress.csv`` and ``stress.md`` there.

    Run folders are played on their own configuration's days; every one must use the same data
    settings (``data:``) as ``config``, so that idle's rows are comparable.
    """
    config = config or ExperimentConfig()
    fault_names = check_faults(list(fault_names or FAULTS))
    policies = [check_policy(p) for p in policies]
    for policy in policies:
        if policy not in BASELINE_POLICIES:
            run_data = load_config(Path(policy) / "config.yaml").data
            if run_data != config.data:
                raise ValueError(f"stress: run {policy} uses data settings {dataclasses.asdict(run_data)}, the stress "
                                 f"config {dataclasses.asdict(config.data)}; pass the run's preset / data options")
    raw = config.to_dict()
    day_tuple = None if days is None else tuple(int(d) for d in days)
    tasks = [StressTask(IDLE, f, False, raw, day_tuple) for f in fault_names]
    tasks += [StressTask(p, f, flt, raw, day_tuple) for p in policies for flt in filters for f in fault_names]
    results = map_runs(run_task, tasks, workers=workers, progress=progress)
    idle = {r["task"].fault: r["steps"] for r in results if r["task"].policy == IDLE}
    rows = [_row(r, idle[r["task"].fault]) for r in results]
    table = pd.DataFrame(rows)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        atomic.write_with(out / "stress.csv", lambda tmp: table.to_csv(tmp, index=False, float_format="%.6g"))
        atomic.write_text(out / "stress.md", stress_markdown(table) + "\n")
    return table


def _row(result: dict[str, Any], idle_steps: pd.DataFrame) -> dict[str, Any]:
    task: StressTask = result["task"]
    fault = FAULTS[task.fault]
    totals = result["totals"]
    row: dict[str, Any] = {"policy": policy_label(task.policy) + ("+filter" if task.safety_filter else ""),
                           "fault": task.fault, "safety_filter": task.safety_filter,
                           **{m: float(totals[m]) for m in STRESS_METRICS}}
    row["note"] = ("reads no voltage measurement"
                   if fault.measurement and task.policy in (IDLE, *BASELINE_POLICIES) else "")
    row["promise"] = ""
    if task.safety_filter:
        steps = result["steps"].merge(idle_steps[["day_index", "step", "vvn"]], on=["day_index", "step"],
                                      suffixes=("", "_idle"))
        above = (steps["vvn"] - steps["vvn_idle"]) > 0  # more violating buses than idle at that step
        relaxed = steps["filter_relaxed"].astype(bool)
        unverified = steps["filter_verified"].eq(False)  # None (no AC flow run) is not False
        row["steps_above_idle"] = int(above.sum())
        row["above_idle_at_demand_floor"] = int((above & relaxed).sum())
        row["promise_broken"] = int((above & ~relaxed).sum())
        if row["promise_broken"]:
            row["promise"] = (f"broken at {row['promise_broken']} steps ({int((above & ~relaxed & unverified).sum())} "
                              f"without a verified candidate within the filter's AC flows)")
        elif row["above_idle_at_demand_floor"]:
            row["promise"] = (f"holds; above idle only at {row['above_idle_at_demand_floor']} steps where the "
                              f"demand floor (p_must) alone violates")
        else:
            row["promise"] = "holds"
    return row


def stress_markdown(table: pd.DataFrame) -> str:
    """The stress table as markdown: one block of rows per fault, the fault's description above."""
    lines = []
    for fault in dict.fromkeys(table["fault"]):
        part = table[table["fault"] == fault]
        lines += [f"**{fault}**: {FAULTS[fault].description}", "",
                  "| policy | cost (AUD) | UD (kWh) | VVN (AC) | VVA (AC, p.u.) | EVs turned away | filter's promise | note |",
                  "|---|---|---|---|---|---|---|---|"]
        for _, r in part.iterrows():
            lines.append(f"| {r['policy']} | {r['cost_aud']:.1f} | {r['unfinished_kwh']:.1f} | {r['vvn']:.0f} | "
                         f"{r['vva_pu']:.3f} | {r['turned_away']:.0f} | {r['promise']} | {r['note']} |")
        lines.append("")
    return "\n".join(lines).rstrip()
