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

``--write tests/data/batched_env_reference.json`` records, for a shorter run of each
configuration (:data:`REFERENCE_STEPS`), the hash and the per-step sums of rewards, safety costs
and observations with a stamp of the machine (CPU model, numpy and its BLAS);
``tests/test_batched_env_reference.py`` replays them: the sums must agree to 1e-9 everywhere,
and the hash exactly on a machine with the same stamp (BLAS picks its kernels by CPU, and the
LinDistFlow products may differ in their last bits elsewhere). ``--check PATH`` compares hashes
against such a file and exits 1 on a mismatch.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path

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


#: steps of each configuration in the committed reference (shorter than the full fingerprint,
#: still past the first day's auto-reset at step 96)
REFERENCE_STEPS = {name: (60 if name == "ac" else 120) for name in CONFIGS}


#: CPU features by which OpenBLAS picks its kernels (a CPU model name alone, e.g. "AMD EPYC", may
#: cover several generations)
BLAS_CPU_FLAGS = ("avx", "avx2", "fma", "avx512f", "avx512vl", "avx512bw", "avx512_bf16", "amx_tile")


def machine_stamp() -> str:
    """CPU model and its vector features, numpy version and BLAS: where these match, the batched
    env's bits should too."""
    cpu = platform.processor() or platform.machine()
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        for line in lines:
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        flags = next((line.split(":", 1)[1].split() for line in lines if line.startswith("flags")), [])
        cpu += " [" + " ".join(f for f in BLAS_CPU_FLAGS if f in flags) + "]"
    except OSError:
        pass
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        blas = f"{blas.get('name')} {blas.get('version')}"
    except Exception:  # noqa: BLE001 - older numpy: the stamp just says so
        blas = "unknown BLAS"
    return f"{cpu}; numpy {np.__version__}; {blas}"


def fingerprint(fields: dict, scale: float, n_steps: int, n_envs: int = 7) -> str:
    """The first 16 hex digits of the run's SHA-256 (see the module docstring)."""
    return trajectory(fields, scale, n_steps, n_envs)[0]


def trajectory(fields: dict, scale: float, n_steps: int, n_envs: int = 7) -> tuple[str, dict[str, list[float]]]:
    """``(hash, sums)`` of a seeded run: ``sums`` holds per step the sum over sub-envs of the
    rewards (AUD), of ``info["cost"]`` (eq. 16) and of the observations, and the number of
    sub-envs done."""
    from evsafe.envs import BatchedEVChargingGrid

    env = BatchedEVChargingGrid(n_envs, n_days=12, **fields)
    env.seed(5)
    first = env.reset()
    digest = hashlib.sha256(first.tobytes())
    sums: dict[str, list[float]] = {"reward": [], "cost": [], "obs": [float(first.sum(dtype=np.float64))],
                                    "dones": []}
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
        sums["reward"].append(float(np.sum(rewards, dtype=np.float64)))
        sums["cost"].append(float(sum(float(info["cost"]) for info in infos)))
        sums["obs"].append(float(obs.sum(dtype=np.float64)))
        sums["dones"].append(int(np.count_nonzero(dones)))
    return digest.hexdigest()[:16], sums


def reference(names: Sequence[str]) -> dict:
    """The committed reference's content for ``names`` (see the module docstring)."""
    configs = {}
    for name in names:
        fields, scale, _ = CONFIGS[name]
        digest, sums = trajectory(fields, scale, REFERENCE_STEPS[name])
        configs[name] = {"steps": REFERENCE_STEPS[name], "hash": digest, **sums}
    return {"machine": machine_stamp(), "configs": configs}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", nargs="+", choices=list(CONFIGS), default=list(CONFIGS),
                        help="configurations to fingerprint (default: all)")
    parser.add_argument("--write", type=Path, help="write the reference of the shorter runs to this JSON file")
    parser.add_argument("--check", type=Path, help="compare the shorter runs' hashes with this reference file")
    args = parser.parse_args(argv)
    import evsafe.envs.batched

    print(f"# {evsafe.envs.batched.__file__}")
    if args.write is not None:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(json.dumps(reference(args.configs), indent=1) + "\n")
        print(f"wrote {args.write}")
        return 0
    if args.check is not None:
        stored = json.loads(args.check.read_text())
        print(f"# recorded on: {stored['machine']}\n# this machine: {machine_stamp()}")
        same = True
        for name in args.configs:
            fields, scale, _ = CONFIGS[name]
            record = stored["configs"][name]
            digest = trajectory(fields, scale, record["steps"])[0]
            same &= digest == record["hash"]
            print(name, digest, "equal" if digest == record["hash"] else f"differs (recorded {record['hash']})")
        return 0 if same else 1
    for name in args.configs:
        fields, scale, n_steps = CONFIGS[name]
        print(name, fingerprint(fields, scale, n_steps), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
