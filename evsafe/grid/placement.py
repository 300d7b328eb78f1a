"""Station layouts by rule on any named network: ``n_stations`` stations of
``chargers_per_station`` chargers each, placed ``weakest``, ``spread`` or ``random(seed)``.

Candidate buses are the non-slack buses with a nominal base load at the network's main voltage
level (the ``vn_kv`` most buses have: the MV level of a SimBench net, not its HV busbar).
Electrical distance is LinDistFlow's: ``depth[m] = R[m, m]`` is the resistance of the path from
the substation to bus ``m`` (the voltage drop per kW drawn at ``m``), and
``d(i, j) = R[i, i] + R[j, j] - 2 R[i, j]`` the resistance of the path between two buses.

``weakest``
    The ``n_stations`` candidates with the largest ``depth`` (the buses whose voltage a kW
    moves most: the ends of the longest, most resistive feeders).
``spread``
    Farthest-point sampling: the weakest bus first, then repeatedly the candidate farthest (in
    ``d``) from every bus chosen so far, which puts stations on different feeders and at
    different depths.
``random``
    ``n_stations`` candidates drawn without replacement by ``numpy.random.default_rng(seed)``.

Buses are returned in ascending order (the station order of the layout).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from evsafe.grid.stations import SESSION_PROFILES, StationSpec

#: Placement rules :class:`StationRule` accepts.
PLACEMENTS: tuple[str, ...] = ("weakest", "spread", "random")


@dataclass(frozen=True)
class StationRule:
    """A station layout by rule (``stations:`` given as a mapping instead of a list).

    Attributes:
        n_stations: number of stations.
        chargers_per_station: chargers of each station.
        placement: ``"weakest"``, ``"spread"`` or ``"random"`` (also written ``"random(SEED)"``).
        seed: seed of ``"random"``.
        charge_kw, discharge_kw, pv_kwp, session_profile: each station's, as :class:`StationSpec`.
    """

    n_stations: int
    chargers_per_station: int = 5
    placement: str = "spread"
    seed: int = 0
    # each station's defaults are StationSpec's (one home for them)
    charge_kw: float = StationSpec.charge_kw
    discharge_kw: float = StationSpec.discharge_kw
    pv_kwp: float = StationSpec.pv_kwp
    session_profile: str = StationSpec.session_profile

    def __post_init__(self) -> None:
        m = re.fullmatch(r"random\((\d+)\)", str(self.placement))
        if m:
            object.__setattr__(self, "placement", "random")
            object.__setattr__(self, "seed", int(m.group(1)))
        for name in ("n_stations", "chargers_per_station"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"stations.{name} must be a positive integer, got {v!r}")
        if self.placement not in PLACEMENTS:
            raise ValueError(f"stations.placement must be one of {PLACEMENTS} (or 'random(SEED)'), "
                             f"got {self.placement!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise ValueError(f"stations.seed must be an int, got {self.seed!r}")
        for name in ("charge_kw", "discharge_kw", "pv_kwp"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"stations.{name} must be a finite number >= 0, got {v!r}")
        if self.session_profile not in SESSION_PROFILES:
            raise ValueError(f"stations.session_profile must be one of {SESSION_PROFILES}, got {self.session_profile!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> StationRule:
        """From a YAML mapping; unknown keys raise ``ValueError`` naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"stations: unknown rule key(s) {unknown} (known: {sorted(known)})")
        if "n_stations" not in data:
            raise ValueError("stations: a rule needs n_stations")
        return cls(**dict(data))

    def place(self, network) -> tuple[StationSpec, ...]:
        """The layout on ``network`` (a :class:`evsafe.grid.network.RadialNetwork`)."""
        buses = place_buses(network, self.n_stations, self.placement, self.seed)
        return tuple(StationSpec(bus=int(b), n_chargers=int(self.chargers_per_station), charge_kw=float(self.charge_kw),
                                 discharge_kw=float(self.discharge_kw), pv_kwp=float(self.pv_kwp),
                                 session_profile=self.session_profile) for b in buses)


def candidate_buses(network) -> np.ndarray:
    """Non-slack buses with a base load at the network's main voltage level, ascending."""
    vn = network.net.bus.vn_kv.to_numpy(dtype=float)
    levels, counts = np.unique(vn, return_counts=True)
    main = levels[np.argmax(counts)]
    ok = (np.arange(network.n_bus) != network.slack_bus) & (vn == main) & (np.asarray(network.base_p_kw) > 0)
    return np.flatnonzero(ok)


def place_buses(network, n_stations: int, placement: str, seed: int = 0) -> np.ndarray:
    """The buses of ``n_stations`` stations by ``placement`` (module docstring), ascending.

    Raises:
        ValueError: more stations than candidate buses, or an unknown placement.
    """
    cand = candidate_buses(network)
    if n_stations > len(cand):
        raise ValueError(f"stations.n_stations = {n_stations} exceeds the {len(cand)} candidate buses of "
                         f"network {network.name!r}")
    a = network.path_matrix()[cand]
    r_common = (a * np.asarray(network.r_pu)) @ a.T  # R restricted to the candidates
    depth = np.diag(r_common)
    if placement == "weakest":
        chosen = np.argsort(-depth, kind="stable")[:n_stations]
    elif placement == "spread":
        dist = depth[:, None] + depth[None, :] - 2.0 * r_common
        chosen = [int(np.argmax(depth))]
        dmin = dist[chosen[0]].copy()
        while len(chosen) < n_stations:
            dmin[chosen] = -np.inf
            k = int(np.argmax(dmin))
            chosen.append(k)
            dmin = np.minimum(dmin, dist[k])
        chosen = np.array(chosen)
    elif placement == "random":
        chosen = np.random.default_rng(seed).choice(len(cand), size=n_stations, replace=False)
    else:
        raise ValueError(f"stations.placement must be one of {PLACEMENTS}, got {placement!r}")
    return np.sort(cand[np.asarray(chosen, dtype=np.int64)])
