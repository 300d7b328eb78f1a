"""Fingerprint of trained weights: one SHA-256 per (algorithm, vec env) over the bytes of every
policy parameter after a short seeded training run.

    python -m benchmarks.hash_trained_weights [--algos sac sacl ddpg] [--vec-envs single batched]

Run it in two checkouts (``git worktree add /tmp/ref <commit>`` and
``PYTHONPATH=/tmp/ref python -m benchmarks.hash_trained_weights``) and compare the lines: equal
hashes mean a refactor left training unchanged to the last bit (env physics, reward shaping, the
algorithm's update). Each run: the built-in experiment (``ExperimentConfig()``: the training
formulation with its energy credit, SAC's and DDPG's cost penalty, SACL's cost critic and
multiplier) on the embedded default scenarios with 4 days, seed 3, 2 sub-envs, 3 x 96 steps with
``learning_starts`` 60 and batch 32, one torch thread.
"""

from __future__ import annotations

import argparse
import hashlib
import os
from collections.abc import Sequence

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

ALGOS = ("sac", "sacl", "ddpg")
VEC_ENVS = ("single", "batched")


def fingerprint(algo: str, vec_env: str, steps: int = 3 * 96) -> str:
    """SHA-256 (first 16 hex digits) of the policy's parameters after ``steps`` training steps."""
    import torch as th

    from evsafe.training.builders import build_scenarios
    from evsafe.training.config import ExperimentConfig, with_overrides
    from evsafe.training.run import build_model, make_training_env

    th.set_num_threads(1)
    n_envs = 1 if vec_env == "single" else 2  # train.vec_env "auto" with one env: a plain single env
    config = with_overrides(ExperimentConfig(), algo=algo, seed=3, episodes=4,
                            data={"n_days": 4, "validation_days": 0},
                            train={"vec_env": "auto" if vec_env == "single" else vec_env, "n_envs": n_envs, "eval_every_episodes": 0,
                                   "select_model": "final"},
                            algo_params={algo: {"learning_starts": 60, "batch_size": 32}})
    scenarios = build_scenarios(config)
    env = make_training_env(config, scenarios)
    model = build_model(config, env, None, scenarios=scenarios)
    model.learn(steps)
    digest = hashlib.sha256()
    for name, tensor in model.policy.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()[:16]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--vec-envs", nargs="+", choices=VEC_ENVS, default=list(VEC_ENVS))
    args = parser.parse_args(argv)
    import evsafe

    print(f"# {evsafe.__file__}")
    for algo in args.algos:
        for vec_env in args.vec_envs:
            print(algo, vec_env, fingerprint(algo, vec_env), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
