# evsafe's Table I: the built-in settings of `evsafe train` and `evsafe reproduce`, written out.
# `evsafe reproduce --config experiments/table1.yaml` is the same run as `evsafe reproduce`
# (tests/test_cli.py keeps this file equal to the built-in defaults). `--quick` lowers only the
# budget (evsafe.reproduce.QUICK_OVERRIDES). Units: cost_penalty_mu in AUD per unit of safety cost;
# env: fields of evsafe.envs.EVChargingGridConfig beyond the paper's defaults (beta 0.5, limits
# 0.95 / 1.05 p.u., sigma 3.0 AUD/kWh): evsafe's training formulation (docs/tuning.md), trained
# under exact AC (voltage_model: ac, the judge of every table); data.preset: the scenario preset
# (stressed_spot: where safety binds and costs, docs/calibration.md); sacl's cost_limit_fraction: the daily
# safety-cost budget as a fraction of uncontrolled charging's at the run's beta;
# train in episodes of one day (96 steps of 0.25 h) over all n_envs copies; energy credit in AUD/kWh.
# data.validation_days: carved from the train days; train.select_model: validation keeps the policy
# its own objective prefers on them (evsafe.training.run.selection_score); demonstrations: none | oracle.
# The paper's own formulation is experiments/table1_paper.yaml.
algo: sacl
seed: 0
env:
  stations: null
  network: case33bw
  voltage_model: ac
  v_lower: 0.95
  v_upper: 1.05
  beta: 0.5
  sigma: 3.0
  kappa_batt: 12000.0
  cycle_life: 3000.0
  dt_h: 0.25
  price_scale_aud_per_kwh: 1.0
  ac_tol_pu: 1.0e-10
  action_mode: deadline_g2v
  action_granularity: station
  trading: greedy
  observation: extended
  base_load: auto
data:
  dir: null
  sessions: null
  prices: null
  solar: null
  preset: stressed_spot
  n_days: null
  split_seed: 0
  validation_days: 12
train:
  episodes: 200
  timesteps: null
  eval_every_episodes: 10
  eval_days: null
  checkpoint_every_episodes: 10
  n_envs: 4
  energy_credit_aud_per_kwh: 0.26
  demonstrations: none
  demo_bc_steps: 2000
  demo_critic_steps: 2000
  demo_cache_dir: null
  select_model: validation
  features: station_summary
  features_hidden: 32
  vec_env: auto
  base: none
  base_mode: shadow
  residual_scale: 0.3
  residual_actor_warmup_days: 40
  base_cache_dir: null
algos:
  sacl:
    learning_rate: 0.0003
    buffer_size: 20000
    learning_starts: 960
    batch_size: 256
    tau: 0.005
    gamma: 0.99
    train_freq: 1
    gradient_steps: 1
    net_arch:
    - 256
    - 256
    ent_coef: 0.001
    n_steps: 1
    cost_limit: null
    cost_limit_fraction: 0.05
    lambda_init: 0.0
    lambda_lr: 0.001
    lambda_max: 20.0
    constraint_estimate: episode
    cost_window_episodes: 5
    policy_kwargs:
      n_cost_critics: 2
  sac:
    learning_rate: 0.0003
    buffer_size: 20000
    learning_starts: 960
    batch_size: 256
    tau: 0.005
    gamma: 0.99
    train_freq: 1
    gradient_steps: 1
    net_arch:
    - 256
    - 256
    ent_coef: 0.001
    n_steps: 1
    cost_penalty_mu: 10.0
  ddpg:
    learning_rate: 0.001
    buffer_size: 20000
    learning_starts: 960
    batch_size: 256
    tau: 0.005
    gamma: 0.99
    train_freq: 1
    gradient_steps: 1
    net_arch:
    - 256
    - 256
    n_steps: 1
    action_noise_sigma: 0.1
    cost_penalty_mu: 10.0
