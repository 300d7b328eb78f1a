"""The demonstrations an experiment's ``train.demonstrations`` names: the AC-safe oracle's train-day plans.

:mod:`evsafe.algos.demonstrations` turns plans into replay-buffer transitions and a warm start;
this module solves the plans for a run's config and scenario set. Plans are solved once per
(scenario set, env config) and cached as ``.npz`` in a folder the caller names (a sweep shares
one), so five seeds do not solve the oracle five times.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from evsafe import atomic
from evsafe.baselines import oracle
from evsafe.envs.ev_charging_grid import EVChargingGridEnv
from evsafe.training.builders import reference_env_config

#: Every session field an oracle plan depends on (hashed into the cache key with the prices, PV and load).
_SESSION_FIELDS = ("station", "charger", "arrival_step", "departure_step", "e_arrival_kwh", "e_target_kwh",
                   "capacity_kwh", "e_min_kwh", "e_max_kwh", "eta_ch", "eta_dis")


def oracle_plans(config: Any, scenarios: Any, cache_dir: str | Path | None = None) -> dict[int, np.ndarray]:
    """The AC-safe oracle's charger powers (kW, ``(T, n_chargers)``) for every train day of
    ``scenarios`` under the run's env config (``config``: an ``ExperimentConfig``), keyed by the
    train-day index; read from / written to ``cache_dir`` when given."""
    ref_config = reference_env_config(config)
    days = scenarios.days("train")
    path = None
    if cache_dir is not None:
        digest = hashlib.sha256(repr(ref_config).encode())
        for day in days:  # every input of the day's LP
            digest.update(day.name.encode())
            for arr in (day.buy_aud_per_kwh, day.sell_aud_per_kwh, day.trade_aud_per_kwh, day.pv_kw,
                        day.base_load_multiplier, *(getattr(day.sessions, f) for f in _SESSION_FIELDS)):
                digest.update(np.ascontiguousarray(arr).tobytes())
        path = Path(cache_dir) / f"oracle_plans_{digest.hexdigest()[:16]}.npz"
        if path.exists():
            with np.load(path) as f:
                return {int(k.split("_")[1]): f[k] for k in f.files}
    env = EVChargingGridEnv(config=ref_config, scenarios=scenarios)
    policy = oracle()
    plans = {}
    for d in range(len(days)):
        env.reset(options={"split": "train", "day": d})
        policy.begin_day(env)
        plans[d] = np.asarray(policy.schedules[-1].p_kw, dtype=float)
    if path is not None:
        atomic.write_with(path, lambda tmp: np.savez_compressed(tmp, **{f"day_{d}": p for d, p in plans.items()}))
    return plans
