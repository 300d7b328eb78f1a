# best trial 2 of 8 (objective 3350.29 AUD on validation days), evsafe tune --algo sacl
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
  preset: stressed
  n_days: null
  split_seed: 0
  validation_days: 12
train:
  episodes: 100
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
  features: flat
  features_hidden: 32
  vec_env: auto
algos:
  sacl:
    learning_rate: 0.00022882733388778425
    buffer_size: 20000
    learning_starts: 960
    batch_size: 256
    tau: 0.005
    gamma: 0.995
    train_freq: 1
    gradient_steps: 1
    net_arch:
    - 256
    - 256
    ent_coef: 0.001
    n_steps: 1
    cost_limit: null
    cost_limit_fraction: 0.1
    lambda_init: 0.0
    lambda_lr: 0.000308213164144295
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
    n_steps: 16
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
    n_steps: 16
    action_noise_sigma: 0.1
    cost_penalty_mu: 10.0
safety_filter:
  enabled: false
  margin_pu: null
  protect_demand: true
  ac_flows: 4
