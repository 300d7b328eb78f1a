"""Base load ``mix`` against ``network`` (each load's own SimBench profile) on the SimBench nets.

For every day of ``ScenarioSet.default(seed=0)`` (75 days, the stressed layout: daily
normalisation, peak multiplier 0.59): the feeder's daily energy (MWh) and peak (MW, quarter-hour),
and the idle network's minimum voltage (p.u., exact AC, lightsim2grid) and AC-violating bus-steps
(outside [0.95, 1.05] p.u.), under ``base_load: mix`` and ``base_load: network``
(evsafe.data.base_load.base_load_kw), and for reference ``native``: SimBench's own time series
``p_mw x pload(t)``, ``q_mvar x qload(t)`` without evsafe's scaling (not an env option).
docs/networks.md quotes the output.

    python experiments/lab/compare_base_load.py [--networks 1-MV-semiurb--0-sw 1-MV-rural--0-sw]
"""

from __future__ import annotations

import argparse

import numpy as np

from evsafe.data import ScenarioSet
from evsafe.data.base_load import base_load_kw
from evsafe.data.simbench_profiles import read_simbench_columns
from evsafe.grid.network import load_network
from evsafe.grid.voltage import make_voltage_model


def native(net, day) -> tuple[np.ndarray, np.ndarray]:
    """SimBench's own per-bus series on the day (quarter-hours): ``p_mw x pload``, ``q_mvar x qload``, kW / kvar."""
    names = tuple(sorted(set(net.load_profile)))
    raw = read_simbench_columns("LoadProfile.csv", tuple(f"{n}_pload" for n in names) + tuple(f"{n}_qload" for n in names))
    rows = slice(96 * day.simbench_day, 96 * (day.simbench_day + 1))
    col = np.array([names.index(p) for p in net.load_profile])
    place = np.zeros((len(col), net.n_bus))
    place[np.arange(len(col)), net.load_bus] = 1.0
    return (raw[rows][:, col] * net.load_p_kw) @ place, (raw[rows][:, len(names) + col] * net.load_q_kvar) @ place


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--networks", nargs="+", default=["1-MV-semiurb--0-sw", "1-MV-rural--0-sw"])
    args = ap.parse_args()
    days = ScenarioSet.default(seed=0)
    days = days.train + days.test
    print("| network | base_load | daily energy (MWh), mean [min, max] | daily peak (MW), mean [min, max] "
          "| idle min v (AC, p.u.) | idle VVN (AC, bus-steps, all days) |")
    print("|---|---|---|---|---|---|")
    for name in args.networks:
        net = load_network(name)
        ac = make_voltage_model("ac", net)
        for mode in ("mix", "network", "native"):
            energy, peak, vmin, vvn = [], [], 9.0, 0
            for day in days:
                p, q = native(net, day) if mode == "native" else base_load_kw(net, day, mode)
                total = p.sum(axis=1) / 1e3
                energy.append(total.sum() * day.dt_h)
                peak.append(total.max())
                ac.reset()
                for t in range(day.n_steps):
                    v = ac.voltages(p[t], q[t])
                    vmin = min(vmin, float(v.min()))
                    vvn += int(np.sum((v < 0.95) | (v > 1.05)))
            e, pk = np.array(energy), np.array(peak)
            print(f"| {name} | {mode} | {e.mean():.1f} [{e.min():.1f}, {e.max():.1f}] | {pk.mean():.2f} "
                  f"[{pk.min():.2f}, {pk.max():.2f}] | {vmin:.4f} | {vvn} |")


if __name__ == "__main__":
    main()
