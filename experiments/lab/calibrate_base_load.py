"""Calibrate the default base-load peak multiplier against pandapower AC power flow.

The base-load multiplier of a step is ``M * shape(t)``, where ``shape`` is the SimBench
household/commercial mix (annual peak 1, see evsafe.data.simbench_profiles) and ``M`` the
peak multiplier applied to every case33bw nominal load (P and Q). For each candidate ``M``
this script counts bus-step voltage violations (|V| outside [0.95, 1.05] p.u., buses 1-32)
per day over all 366 SimBench days at 15-min steps,

* without EVs, and
* with all 20 chargers (4 stations at buses 8, 12, 22, 30, 5 x 22 kW, unity power factor)
  charging at full power during the evening peak 17:00-21:00 (and, for reference,
  during the ACN morning arrival peak 08:00-12:00).

Two normalisations of the mix are tabulated: ``annual`` (peak of the year = 1) and
``daily`` (each day's peak = 1, the default of evsafe.data.base_load_multiplier).

Method: the bus voltages are monotone in the load level, so pandapower ``runpp`` is run on
a grid of total multipliers m in [0, 1.2] (step 0.005) for each EV case, and each step's
voltages are interpolated linearly in m (a direct runpp check of a few days is printed:
the interpolated and direct counts must agree).

Usage::

    python experiments/lab/calibrate_base_load.py
"""

from __future__ import annotations

import time

import numpy as np
import pandapower as pp
import pandapower.networks as pn

from evsafe.data.simbench_profiles import base_load_shape
from evsafe.grid.stations import PAPER_STATIONS

V_MIN, V_MAX = 0.95, 1.05
CANDIDATES = np.round(np.arange(0.60, 1.401, 0.1), 2)
CANDIDATES_DAILY = np.round(np.arange(0.50, 0.701, 0.02), 2)
M_GRID = np.round(np.arange(0.0, 1.2001, 0.005), 3)
WINDOWS = {"evening 17-21h": (68, 84), "morning 08-12h": (32, 48)}  # quarter-hour steps


class Case33:
    def __init__(self) -> None:
        self.net = pn.case33bw()
        self.p0 = self.net.load.p_mw.to_numpy().copy()
        self.q0 = self.net.load.q_mvar.to_numpy().copy()
        self.ev = pp.create_load(self.net, bus=PAPER_STATIONS[0].bus, p_mw=0.0, name="ev-probe")
        self.ev_loads = [self.ev] + [
            pp.create_load(self.net, bus=s.bus, p_mw=0.0, name=f"ev-{s.bus}") for s in PAPER_STATIONS[1:]
        ]

    def voltages(self, m: float, ev_kw_per_station: float) -> np.ndarray:
        base = self.net.load.index.isin(self.ev_loads)
        self.net.load.loc[~base, "p_mw"] = self.p0 * m
        self.net.load.loc[~base, "q_mvar"] = self.q0 * m
        self.net.load.loc[self.ev_loads, "p_mw"] = ev_kw_per_station / 1000.0
        self.net.load.loc[self.ev_loads, "q_mvar"] = 0.0
        pp.runpp(self.net, algorithm="nr", init="flat", tolerance_mva=1e-9)
        return self.net.res_bus.vm_pu.to_numpy()[1:]


def violations(v: np.ndarray) -> np.ndarray:
    return ((v < V_MIN) | (v > V_MAX)).sum(axis=-1)


def main() -> None:
    t0 = time.time()
    case = Case33()
    ev_kw = sum(s.n_chargers * s.charge_kw for s in PAPER_STATIONS[:1])  # per station, kW
    table = {}
    for label, kw in (("no EV", 0.0), ("EV", ev_kw)):
        table[label] = np.stack([case.voltages(m, kw) for m in M_GRID])  # (n_grid, 32)
    v_nom = case.voltages(1.0, 0.0)
    print(f"case33bw at nominal load (m = 1): {int((v_nom < V_MIN).sum())} of 32 load buses below {V_MIN} p.u. "
          f"({int((v_nom < V_MIN).sum())} of 33 incl. the slack), min |V| = {v_nom.min():.4f} p.u.")
    print(f"power-flow grid: {2 * M_GRID.size} runpp calls in {time.time() - t0:.1f} s")

    def interp(label: str, m: np.ndarray) -> np.ndarray:
        tab = table[label]
        return np.stack([np.interp(m, M_GRID, tab[:, b]) for b in range(tab.shape[1])], axis=-1)

    annual = np.asarray(base_load_shape())  # (366, 96), annual peak 1
    print(f"SimBench mix: annual mean/peak {annual.mean():.3f}; daily peak quantiles (of annual peak) "
          f"p50 {np.quantile(annual.max(1), 0.5):.3f}, p90 {np.quantile(annual.max(1), 0.9):.3f}")
    daily = annual / annual.max(axis=1, keepdims=True)
    print(f"daily-normalised mix: evening 17-21h mean {daily[:, 68:84].mean():.3f}, morning 08-12h mean "
          f"{daily[:, 32:48].mean():.3f} of the day's peak")
    for name, shape, candidates in (("annual", annual, CANDIDATES), ("daily", daily, CANDIDATES_DAILY)):
        print(f"\nnormalisation = {name!r}: bus-step violations per day over the 366 days")
        _table(shape, candidates, interp)
    _check(case, daily, interp, ev_kw)
    print(f"done in {time.time() - t0:.1f} s")


def _table(shape, candidates, interp) -> None:
    header = (f"{'M':>5} {'noEV mean/day':>13} {'noEV p95':>8} {'noEV max':>8} {'days>0':>6} "
              + " ".join(f"{'EV ' + k + ' mean/day':>26} {'min/day':>7}" for k in WINDOWS))
    print(header)
    for M in candidates:
        m = shape * M
        base_counts = violations(interp("no EV", m)).sum(axis=1)  # per day
        row = (f"{M:5.2f} {base_counts.mean():13.2f} {np.quantile(base_counts, 0.95):8.1f} "
               f"{base_counts.max():8d} {(base_counts > 0).sum():6d} ")
        for a, b in WINDOWS.values():
            v_ev = interp("EV", m[:, a:b])
            counts = base_counts - violations(interp("no EV", m[:, a:b])).sum(axis=1) + violations(v_ev).sum(axis=1)
            row += f"{counts.mean():26.1f} {counts.min():7d} "
        print(row)


def _check(case, shape, interp, ev_kw) -> None:
    # Direct check of the interpolation: full runpp on a few days at the chosen default.
    from evsafe.data.simbench_profiles import DEFAULT_PEAK_LOAD_MULTIPLIER as M

    v0, v1 = case.voltages(M, 0.0), case.voltages(M, ev_kw)
    print(f"at m = {M} (a day's peak step, default): {violations(v0)} buses violate without EVs "
          f"(min |V| {v0.min():.4f} p.u.), {violations(v1)} with all 20 chargers at 22 kW (min |V| {v1.min():.4f} p.u.)")
    peak_day = int(shape.max(axis=1).argmax())
    for day in (peak_day, 15, 200):
        m = shape[day] * M
        direct = np.array([violations(case.voltages(x, 0.0)) for x in m]).sum()
        a, b = WINDOWS["evening 17-21h"]
        direct_ev = direct - np.array([violations(case.voltages(x, 0.0)) for x in m[a:b]]).sum() + np.array(
            [violations(case.voltages(x, ev_kw)) for x in m[a:b]]).sum()
        approx = violations(interp("no EV", m)).sum()
        approx_ev = approx - violations(interp("no EV", m[a:b])).sum() + violations(interp("EV", m[a:b])).sum()
        vmin = min(case.voltages(x, 0.0).min() for x in m)
        print(f"check M={M} day {day}: no EV direct {direct} vs interpolated {approx}; evening EV direct "
              f"{direct_ev} vs interpolated {approx_ev}; min |V| no EV {vmin:.4f} p.u.")


if __name__ == "__main__":
    main()
