"""Where a training run's wall time goes: gradient steps, env rollouts, evaluations.

    python -m benchmarks.profile_training [--algo sacl] [--episodes 40] [--eval-every 20] [--vec-env auto]

Trains the built-in settings (the default preset ``stressed_spot``, exact AC) for ``--episodes`` days into a temporary
folder under :mod:`cProfile` and prints the cumulative seconds of SB3's ``train`` (the gradient
steps), ``collect_rollouts`` (env steps and the actions to take them) and evsafe's
``evaluate`` (the learning-curve and validation evaluations), with the number of calls.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time


def main() -> None:
    from evsafe.training.config import ALGOS, VEC_ENVS, ExperimentConfig, with_overrides
    from evsafe.training.run import train

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=ALGOS, default="sacl")
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--eval-every", type=int, default=20)
    p.add_argument("--vec-env", choices=VEC_ENVS, default="auto")
    args = p.parse_args()
    config = with_overrides(ExperimentConfig(), algo=args.algo, seed=0, episodes=args.episodes,
                            train={"vec_env": args.vec_env, "eval_every_episodes": args.eval_every,
                                   "checkpoint_every_episodes": 0})
    profiler = cProfile.Profile()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        profiler.runcall(train, config, f"{tmp}/run")
        wall = time.perf_counter() - t0
    stats = pstats.Stats(profiler).stats  # {(file, line, name): (cc, nc, tt, ct, callers)}
    train_file = {"sacl": "evsafe/algos/sac_lagrangian.py", "sac": "stable_baselines3/sac/sac.py",
                  "ddpg": "stable_baselines3/td3/td3.py"}[args.algo]
    parts = {"gradient steps (train)": ("train", train_file),
             "rollouts (collect_rollouts)": ("collect_rollouts", "stable_baselines3/common/off_policy_algorithm.py"),
             "evaluations (evaluate)": ("evaluate", "evsafe/evaluation.py")}
    print(f"{args.algo}, {args.episodes} training days, vec_env {args.vec_env}: wall {wall:.1f} s")
    for label, (func, file) in parts.items():
        hits = [(nc, ct) for (f, _, name), (_, nc, _, ct, _) in stats.items() if name == func and f.endswith(file)]
        nc, ct = max(hits, key=lambda h: h[1]) if hits else (0, 0.0)
        print(f"  {label}: {ct:.1f} s in {nc} calls ({1000 * ct / max(nc, 1):.1f} ms each)")


if __name__ == "__main__":
    main()
