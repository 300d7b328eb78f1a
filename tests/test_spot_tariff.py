"""The spot pass-through buy tariff (preset ``stressed_spot``): its prices, the forecast that stands in
for it before the day, and that no observation or reference controller reads a future spot price."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from evsafe.baselines import rule_based
from evsafe.data import ScenarioSet
from evsafe.data.presets import PRESETS
from evsafe.data.tariffs import SpotPassThroughTariff, TOUTariff, trade_aud_per_kwh
from evsafe.envs.ev_charging_grid import EVChargingGridEnv


def test_spot_tariff_passes_the_wholesale_price_through():
    tariff = SpotPassThroughTariff(adder_aud_per_kwh=0.1)
    sell = np.linspace(-0.5, 0.3, 24)
    np.testing.assert_allclose(tariff.day_buy_aud_per_kwh(1.0, sell), sell + 0.1, rtol=0, atol=1e-15)
    assert tariff.day_buy_aud_per_kwh(1.0, sell)[0] == pytest.approx(-0.4)  # a negative retail price is kept
    assert not SpotPassThroughTariff.published_in_advance and TOUTariff.published_in_advance
    np.testing.assert_array_equal(TOUTariff().day_buy_aud_per_kwh(1.0, sell), TOUTariff().buy_aud_per_kwh(1.0))
    with pytest.raises(ValueError, match="adder_aud_per_kwh"):
        SpotPassThroughTariff(adder_aud_per_kwh=float("nan"))
    with pytest.raises(ValueError, match=r"shape \(24,\)"):
        tariff.day_buy_aud_per_kwh(1.0, sell[:5])


@pytest.fixture(scope="module")
def spot_set() -> ScenarioSet:
    return ScenarioSet.default(seed=0, n_days=6, dt_h=1.0, preset="stressed_spot")


def test_spot_preset_buys_at_wholesale_plus_adder_with_a_train_mean_forecast(spot_set):
    adder = PRESETS["stressed_spot"].tariff.adder_aud_per_kwh
    days = spot_set.train + spot_set.test
    for s in days:
        np.testing.assert_array_equal(s.buy_aud_per_kwh, s.sell_aud_per_kwh + adder)
        np.testing.assert_array_equal(s.trade_aud_per_kwh, trade_aud_per_kwh(s.buy_aud_per_kwh, s.sell_aud_per_kwh))
    forecast = np.mean([s.buy_aud_per_kwh for s in spot_set.train], axis=0)  # train days only
    for s in days:
        np.testing.assert_array_equal(s.buy_ahead_aud_per_kwh, forecast)
    assert any(not np.allclose(s.buy_aud_per_kwh, forecast) for s in spot_set.test)
    assert "spot pass-through buy tariff" in spot_set.source
    # the TOU presets publish their tariff: no forecast, the price itself is known
    tou = ScenarioSet.default(seed=0, n_days=6, dt_h=1.0, preset="stressed")
    for s in tou.train + tou.test:
        assert s.buy_forecast_aud_per_kwh is None and s.buy_ahead_aud_per_kwh is s.buy_aud_per_kwh
    # the same days, wholesale prices, PV and sessions as `stressed`: only the tariff differs
    for a, b in zip(tou.train + tou.test, days, strict=True):
        assert a.name == b.name
        np.testing.assert_array_equal(a.sell_aud_per_kwh, b.sell_aud_per_kwh)
        np.testing.assert_array_equal(a.pv_kw, b.pv_kw)
        np.testing.assert_array_equal(a.sessions.arrival_step, b.sessions.arrival_step)
        np.testing.assert_array_equal(a.sessions.e_target_kwh, b.sessions.e_target_kwh)
    # a forecast needs train days: a spot set without any is refused, not filled with the days' own prices
    with pytest.raises(ValueError, match="no train days"):
        ScenarioSet.default(seed=0, n_days=1, dt_h=1.0, preset="stressed_spot", test_fraction=0.6)


def with_future_buy_changed(scenario, last_step: int):
    """``scenario`` with the buy price of every step after ``last_step`` changed (the forecast kept)."""
    later = np.arange(scenario.n_steps) > last_step
    buy = np.where(later, scenario.buy_aud_per_kwh[::-1] - 0.3, scenario.buy_aud_per_kwh)
    return dataclasses.replace(scenario, buy_aud_per_kwh=buy,
                               trade_aud_per_kwh=trade_aud_per_kwh(buy, scenario.sell_aud_per_kwh))


def play(spot_set: ScenarioSet, day, steps: int, policy=None, **config):
    """Observations (and the policy's actions) of the first ``steps`` steps of ``day``; the policy,
    if any, keeps the day it began."""
    scenarios = ScenarioSet(spot_set.train, (day,), spot_set.stations, spot_set.dt_h, "test")
    env = EVChargingGridEnv(scenarios=scenarios, voltage_model="lindistflow", **config)
    obs, _ = env.reset(seed=0, options={"split": "test", "day": 0})
    if policy is not None:
        policy.begin_day(env)
    observations, actions = [obs], []
    for _ in range(steps):
        action = policy.act(obs) if policy is not None else np.zeros(env.action_space.shape)
        actions.append(np.asarray(action, dtype=float))
        obs, *_ = env.step(action)
        observations.append(obs)
    return np.stack(observations), np.stack(actions)


def test_extended_observation_shows_no_future_spot_price(spot_set):
    last = 12
    day = spot_set.test[0]
    a, _ = play(spot_set, day, last + 2, observation="extended")
    b, _ = play(spot_set, with_future_buy_changed(day, last), last + 2, observation="extended")
    np.testing.assert_array_equal(a[:last + 1], b[:last + 1])  # up to step `last`: the same
    assert not np.array_equal(a[last + 1], b[last + 1])  # the current price is observed


def test_rule_based_reads_the_spot_forecast_not_the_day(spot_set):
    last = 14
    day = spot_set.test[0]
    power = {"action_mode": "power", "action_granularity": "charger", "trading": "agent"}
    rule_a, rule_b = rule_based(), rule_based()
    _, a = play(spot_set, day, last + 1, policy=rule_a, **power)
    _, b = play(spot_set, with_future_buy_changed(day, last), last + 1, policy=rule_b, **power)
    np.testing.assert_array_equal(a, b)
    n_stations = len(spot_set.stations)
    assert np.abs(a[:, :-n_stations]).max() > 0.1  # the chargers act (the trade entries are always +-1)
    # its plan of the day (price peak, cheapest price ahead for the V2G round trip) is the forecast's
    np.testing.assert_array_equal(rule_a._peak, rule_b._peak)
    np.testing.assert_array_equal(rule_a._min_buy_after, rule_b._min_buy_after)
    forecast = day.buy_forecast_aud_per_kwh
    np.testing.assert_array_equal(rule_a._min_buy_after, np.minimum.accumulate(forecast[::-1])[::-1])
    assert rule_a._peak.any() and not rule_a._peak.all()


def test_rule_peak_under_tou_is_the_peak_rate():
    # a published tariff keeps the rule's definition: the steps at the day's maximum rate
    tou = ScenarioSet.default(seed=0, n_days=2, dt_h=1.0, preset="stressed")
    env = EVChargingGridEnv(scenarios=tou, voltage_model="lindistflow", action_mode="power",
                            action_granularity="charger", trading="agent")
    env.reset(seed=0)
    rule = rule_based()
    rule.begin_day(env)
    hours = np.arange(24)
    np.testing.assert_array_equal(rule._peak, ((hours >= 7) & (hours < 9)) | ((hours >= 17) & (hours < 20)))


def test_spot_preset_on_real_aemo_prices(shared_data):
    ss = ScenarioSet.from_files(prices=shared_data / "aemo/PRICE_AND_DEMAND_202401_VIC1.csv", seed=1,
                                preset="stressed_spot")
    days = ss.train + ss.test
    first = min(days, key=lambda s: s.name)  # 2024-01-01; its first 15-min step is the mean of the
    # first three 5-min prices (51.80, 64.27, 52.67 AUD/MWh), plus the 0.12 AUD/kWh adder
    assert first.buy_aud_per_kwh[0] == pytest.approx((51.80 + 64.27 + 52.67) / 3 / 1000 + 0.12)
    for s in days:
        np.testing.assert_array_equal(s.buy_aud_per_kwh, s.sell_aud_per_kwh + 0.12)
        np.testing.assert_array_equal(s.buy_ahead_aud_per_kwh, np.mean([d.buy_aud_per_kwh for d in ss.train], axis=0))
