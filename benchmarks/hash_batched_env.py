"""Fingerprint of BatchedEVChargingGrid's transitions: one SHA-256 per configuration over the
bytes of every observation, reward, done flag and ``info`` value of a seeded run.

    python -m benchmarks.hash_batched_env

Run it in two checkouts (for example ``git worktree add /tmp/ref <commit>`` and
``PYTHONPATH=/tmp/ref python -m benchmarks.hash_batched_env``) and compare the lines: equal
hashes mean the two versions step the batched env identically, to the last bit and the sign of
every zero. Each configuration: 7 sub-envs, the embedded default scenarios with 12 days (so the
day stacks grow past their first 8 slots), ``seed(5)``, 300 steps of uniform random actions from
``default_rng(7)`` (exact AC: 120), with a sub-env's actions set to 0.0 every 17th step and to
-0.0 every 23rd, across auto-resets.
"""

from __future__ import annotations

import argparse
import hashlib
import os
from collections.abc import Sequence

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

TRAINING = {"action_mode": "deadline_g2v", "action_granularity": "station", "trading": "greedy",
            "observation": "extended"}
PAPER = {"action_mode": "power", "action_granularity": "charger", "trading": "agent", "observation": "paper"}
#: name -> (env fields, action scale, steps)
CONFIGS = {
    "training_stressed": ({**TRAINING, "preset": "stressed"}, 1.0, 300),
    "training_stressed_over": ({**TRAINING, "preset": "stressed"}, 1.4, 300),
    "paper_clipped": (PAPER, 1.3, 300),
    "deadline_fleet": ({"action_mode": "deadline", "action_granularity": "fleet", "trading": "agent",
                        "observation": "extended", "preset": "stressed"}, 1.0, 300),
    "deadline_charger_paperobs": ({"action_mode": "deadline", "action_granularity": "charger", "trading": "agent",
                                   "observation": "paper", "preset": "stressed"}, 1.05, 300),
    "semiurb": ({**TRAINING, "network": "1-MV-semiurb--0-sw",
                 "stations": {"n_stations": 20, "chargers_per_station": 5, "placement": "spread"}}, 1.0, 300),
    "ac": ({**TRAINING, "voltage_model": "ac", "preset": "stressed"}, 1.0, 120),
}


def fingerprint(fields: dict, scale: float, n_steps: int, n_envs: int = 7) -> str:
    from evsafe.envs import BatchedEVChargingGrid

    env = BatchedEVChargingGrid(n_envs, n_days=12, **fields)
    env.seed(5)
    digest = hashlib.sha256(env.reset().tobytes())
    rng = np.random.default_rng(7)
    for i in range(n_steps):
        actions = rng.uniform(-scale, scale, size=(n_envs, env.action_space.shape[0]))
        if i % 17 == 3:
            actions[i % n_envs] = 0.0
        if i % 23 == 5:
            actions[(i + 1) % n_envs] = -0.0
        obs, rewards, dones, infos = env.step(actions)
        for array in (obs, rewards, dones):
            digest.update(array.tobytes())
        for info in infos:
            for key, value in info.items():
                digest.update(key.encode())
                digest.update(np.asarray(value).tobytes())
    return digest.hexdigest()[:16]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", choices=list(CONFIGS), default=list(CONFIGS),
                        help="configurations to fingerprint (default: all)")
    args = parser.parse_args(argv)
    import evsafe.envs.batched

    print(f"# {evsafe.envs.batched.__file__}")
    for name in args.configs:
        fields, scale, n_steps = CONFIGS[name]
        print(name, fingerprint(fields, scale, n_steps), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
