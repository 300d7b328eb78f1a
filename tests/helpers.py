"""Helpers shared by the test modules: hand-built days (96 quarter-hours, or 24 hours on two stations), a
day's rollout, the tiny experiment config."""

from __future__ import annotations

import numpy as np

from evsafe.data import EVSessions, Scenario
from evsafe.grid import StationSpec

#: Steps of a hand-built day and their length (hours).
N = 96
DT = 0.25

#: A tiny experiment (YAML mapping): small networks, a 1-day warm-up, the paper's 20 chargers and
#: 5 days (4 train, 1 test), so a training episode takes about a second and the reference policies
#: (MPC, AC oracle) stay quick.
TINY = {
    "data": {"preset": "paper", "n_days": 5, "validation_days": 1},
    "train": {"episodes": 2, "eval_every_episodes": 1, "eval_days": 1, "checkpoint_every_episodes": 1,
              "n_envs": 1},
    "algos": {a: {"learning_starts": 48, "batch_size": 32, "net_arch": [32, 32], "buffer_size": 2000}
              for a in ("sacl", "sac", "ddpg")},
}


def hand_sessions(rows, capacity_kwh: float = 60.0, e_min_kwh: float = 6.0, e_max_kwh: float = 54.0,
                  eta: float = 0.95) -> EVSessions:
    """EVs from rows ``(station, charger, arrival_step, departure_step, e_arrival_kwh, e_target_kwh)``,
    all with the same battery (kWh) and efficiency."""
    st, ch, a, d, e0, e1 = (list(c) for c in zip(*rows, strict=True))
    n = len(rows)
    return EVSessions(station=st, charger=ch, arrival_step=a, departure_step=d, e_arrival_kwh=e0, e_target_kwh=e1,
                      capacity_kwh=[capacity_kwh] * n, e_min_kwh=[e_min_kwh] * n, e_max_kwh=[e_max_kwh] * n,
                      eta_ch=[eta] * n, eta_dis=[eta] * n)


def hand_scenario(name: str = "hand", base: float = 0.5) -> Scenario:
    # a day on the paper's layout (PAPER_STATIONS): envs built from it take preset="paper", the
    # layout a plain Scenario gets when no stations are given
    """One day, 4 stations: TOU-like buy price, sinusoidal sell price, a PV bell, an evening
    base-load bump; 7 EVs incl. two consecutive on one charger, one arriving at step 0 and
    two staying to the end of the day (departure_step == 96)."""
    h = np.arange(N) * DT
    buy = np.where((h >= 17) & (h < 20), 0.34, 0.20)
    sell = 0.05 + 0.08 * np.sin(h / 24 * 2 * np.pi)
    pv = np.clip(np.sin((h - 6) / 12 * np.pi), 0, None)[:, None] * np.array([13.0, 13.0, 10.0, 13.0])
    mult = base + 0.2 * np.exp(-(((h - 18) / 2) ** 2))
    sessions = EVSessions(
        station=[0, 0, 1, 2, 3, 3, 1],
        charger=[0, 0, 1, 4, 2, 2, 0],
        arrival_step=[0, 40, 30, 70, 10, 50, 60],
        departure_step=[30, 96, 60, 90, 45, 96, 64],
        e_arrival_kwh=[10.0, 20.0, 15.0, 30.0, 6.0, 12.0, 20.0],
        e_target_kwh=[40.0, 45.0, 35.0, 50.0, 30.0, 54.0, 54.0],
        capacity_kwh=[60.0, 60.0, 50.0, 60.0, 60.0, 60.0, 60.0],
        e_min_kwh=[6.0, 6.0, 5.0, 6.0, 6.0, 6.0, 6.0],
        e_max_kwh=[54.0, 54.0, 45.0, 54.0, 54.0, 54.0, 54.0],
        eta_ch=[0.95, 0.95, 0.9, 0.95, 0.95, 0.95, 0.95],
        eta_dis=[0.95, 0.95, 0.85, 0.95, 0.95, 0.95, 0.95],
    )
    return Scenario(name, DT, buy, sell, (buy + sell) / 2, pv, mult, sessions, EVSessions.empty())


#: Two stations of a small hand-built hourly layout (on the default network's buses 17 and 32).
HOURLY_STATIONS = (StationSpec(bus=17, n_chargers=3, charge_kw=22.0, discharge_kw=22.0, pv_kwp=13.0),
                   StationSpec(bus=32, n_chargers=2, charge_kw=11.0, discharge_kw=11.0, pv_kwp=10.0))


def hourly_day(name: str, rows, buy: np.ndarray, sell: np.ndarray, load: float = 0.5) -> Scenario:
    """A 24-step day of one-hour steps on :data:`HOURLY_STATIONS`: the buy and sell prices given
    (AUD/kWh, ``(24,)``), a PV bell per station (13 and 10 kW peak), a base-load multiplier rising
    from ``0.6 load`` in the morning to ``load`` in the afternoon, and the EVs of ``rows``
    (:func:`hand_sessions`); the trading price is the midpoint."""
    hours = np.arange(24)
    sun = np.clip(np.sin((hours + 0.5 - 6.0) / 12.0 * np.pi), 0.0, None)
    mult = load * (0.6 + 0.4 * np.sin(np.clip(hours - 6, 0, None) / 18.0 * np.pi))
    return Scenario(name, 1.0, buy, sell, 0.5 * (buy + sell), np.outer(sun, [13.0, 10.0]), mult, hand_sessions(rows),
                    EVSessions.empty())


def run_day(env, actions, options=None, seed=0):
    obs, info = env.reset(seed=seed, options=options)
    out = {"obs": [obs], "reward": [], "info": []}
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out["obs"].append(obs)
        out["reward"].append(r)
        out["info"].append(info)
        assert not trunc
        if term:
            break
    assert term
    return out


def random_actions(env, seed, n=N):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, env.action_space.shape[0])).astype(np.float32)
