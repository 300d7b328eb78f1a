# evsafe's Table I: `evsafe reproduce --config experiments/table1.yaml` is the same sweep as
# `evsafe reproduce`. The built-in settings live in one place, evsafe/training/config.py (ALGO_TABLE
# for the algorithms' hyperparameters, DEFAULT_ENV for the training formulation, the dataclasses for
# data / train / safety_filter); a YAML names only what it changes from them, and this one changes
# nothing. `evsafe config` prints every resolved setting (and `evsafe config --config FILE` those of
# a YAML of yours); `--quick` lowers only the budget (evsafe.reproduce.QUICK_OVERRIDES). The paper's
# own formulation is experiments/table1_paper.yaml.
{}
