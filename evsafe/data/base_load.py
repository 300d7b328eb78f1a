"""The base load of a network's buses on a scenario's day: the SimBench mix, or each load's own profile.

This joins a :class:`~evsafe.grid.network.RadialNetwork` (the grid, which knows nothing of
scenarios) with a :class:`~evsafe.data.scenario.Scenario` and the SimBench profiles, so it lives in
the data layer, above the grid.
"""

from __future__ import annotations

import numpy as np

from evsafe.data.scenario import Scenario
from evsafe.data.simbench_profiles import load_profile_names, load_profile_steps, mix_steps
from evsafe.grid.network import RadialNetwork

#: ``EVChargingGridConfig.base_load``: where each bus's base load comes from (docs/networks.md).
#: ``"mix"``: the nominal load x the scenario's ``base_load_multiplier[t]`` (the SimBench
#: household/commercial mix, the same on every bus); ``"network"``: each load's own SimBench
#: profile (its ``profile`` column) at the mix's level, :func:`base_load_kw`; ``"auto"`` (the
#: default): ``"network"`` on a net whose loads all name a profile (the SimBench nets), else ``"mix"``.
BASE_LOADS: tuple[str, ...] = ("auto", "mix", "network")


def resolve_base_load(network: RadialNetwork, base_load: str, field: str = "base_load") -> str:
    """``"mix"`` or ``"network"`` for ``base_load`` (:data:`BASE_LOADS`) on ``network``.

    Raises:
        ValueError: ``base_load`` not in :data:`BASE_LOADS`, or ``"network"`` on a net without
            load profiles (both naming ``field``).
    """
    if not isinstance(base_load, str) or base_load not in BASE_LOADS:
        raise ValueError(f"{field} must be one of {BASE_LOADS}, got {base_load!r}")
    profiles = network.load_profile
    if base_load == "auto":
        base_load = "network" if profiles and all(p is not None for p in profiles) else "mix"
    if base_load == "mix":
        return base_load
    if profiles is None or not profiles:
        raise ValueError(f"{field} = 'network': network {network.name!r} has no load profiles (its load table "
                         f"has no 'profile' column); use 'mix'")
    known = load_profile_names()
    for name, prof in zip(network.load_name, profiles, strict=True):
        if prof not in known:
            raise ValueError(f"{field} = 'network': load {name!r} of network {network.name!r} names the load "
                             f"profile {prof!r}, which is not in SimBench's LoadProfile.csv")
    return base_load


def base_load_kw(network: RadialNetwork, scenario: Scenario, base_load: str = "mix") -> tuple[np.ndarray, np.ndarray]:
    """Per-bus base load of every step of ``scenario``: ``(p_kw, q_kvar)``, each ``(n_steps, n_bus)``.

    ``base_load="mix"``: ``base_p_kw x base_load_multiplier[t]`` (and Q likewise), the same
    profile on every bus. ``"network"``: every load ``l`` follows its own SimBench profile on the
    scenario's SimBench day ``d`` (``scenario.simbench_day``),

        ``p_l[t] = level[t] x p_nom_l x pload_l(d, t) / mean_year(pload_l)``, kW,
        ``q_l[t] = level[t] x q_nom_l x qload_l(d, t) / mean_year(pload_l)``, kvar,

    with ``level[t] = base_load_multiplier[t] / mix[t]``, the scenario's multiplier per unit of
    the SimBench mix it was made from at annual mean 1 (:func:`~evsafe.data.simbench_profiles.mix_steps`;
    for ``ScenarioSet`` days a constant of the day: the preset's scale of that day). So each load
    replaces the mix by its own profile at the same annual-mean level: under ``"annual"``
    normalisation every load's annual energy is the mix's; under ``"daily"`` (the presets) each
    day gets the mix's scale of that day. ``"auto"`` is resolved by :func:`resolve_base_load`.

    Raises:
        ValueError: a scenario without ``simbench_day``, a load whose profile is not in
            SimBench's ``LoadProfile.csv`` (naming the load and the profile).
    """
    mode = resolve_base_load(network, base_load)
    mult = np.asarray(scenario.base_load_multiplier, dtype=float)
    if mode == "mix":
        return np.outer(mult, network.base_p_kw), np.outer(mult, network.base_q_kvar)
    if scenario.simbench_day is None:
        raise ValueError(f"Scenario {scenario.name!r} has no simbench_day: base_load = 'network' reads each load's "
                         f"profile on the scenario's SimBench day (ScenarioSet.default / from_files set it)")
    names = tuple(sorted(set(network.load_profile)))
    column = np.array([names.index(p) for p in network.load_profile])
    p_rel, q_rel = load_profile_steps(names, scenario.simbench_day, scenario.dt_h)
    if p_rel.shape[0] != mult.shape[0]:
        raise ValueError(f"Scenario {scenario.name!r}: {mult.shape[0]} steps, its SimBench day has {p_rel.shape[0]}")
    level = mult / mix_steps(scenario.simbench_day, scenario.dt_h)
    place = np.zeros((len(column), network.n_bus))
    place[np.arange(len(column)), network.load_bus] = 1.0
    p = (p_rel[:, column] * network.load_p_kw) @ place
    q = (q_rel[:, column] * network.load_q_kvar) @ place
    return p * level[:, None], q * level[:, None]
