# The paper's formulation (Table I as the paper trains it), kept reproducible next to evsafe's
# defaults: per-charger power actions (action_mode: power, a P^ch / a P^disch projected onto the
# feasible interval), the paper's observation, one trading action per station, no reward credit,
# one env, scalar Lagrange multiplier, 100 training days, the paper's layout (data.preset: paper)
# and its voltage model (LinDistFlow) in training. Hyperparameters are the ones tuned for
# this formulation in the first tuning study (CHANGELOG.md, 2026-12-13) (16-step returns, fixed entropy 0.01).
#   evsafe reproduce --config experiments/table1_paper.yaml --out results/paper
algo: sacl
seed: 0
env:
  stations: null
  voltage_model: lindistflow
  v_lower: 0.95
  v_upper: 1.05
  beta: 0.5
  sigma: 3.0
  kappa_batt: 12000.0
  cycle_life: 3000.0
  dt_h: 0.25
  price_scale_aud_per_kwh: 1.0
  ac_tol_pu: 1.0e-10
  action_mode: power
  action_granularity: charger
  trading: agent
  observation: paper
data:
  dir: null
  sessions: null
  prices: null
  solar: null
  preset: paper
  n_days: null
  split_seed: 0
  validation_days: 0
train:
  episodes: 100
  timesteps: null
  eval_every_episodes: 10
  eval_days: null
  checkpoint_every_episodes: 10
  n_envs: 1
  energy_credit_aud_per_kwh: 0.0
  features: flat
algos:
  sacl:
    learning_rate: 0.0003
    buffer_size: 100000
    learning_starts: 960
    batch_size: 256
    tau: 0.005
    gamma: 0.99
    train_freq: 1
    gradient_steps: 1
    net_arch:
    - 256
    - 256
    ent_coef: 0.01
    n_steps: 16
    cost_limit: null
    cost_limit_fraction: 0.1
    lambda_init: 0.0
    lambda_lr: 0.001
    lambda_max: 20.0
    constraint_estimate: episode
    cost_window_episodes: 5
    policy_kwargs:
      n_cost_critics: 2
  sac:
    learning_rate: 0.0003
    buffer_size: 100000
    learning_starts: 960
    batch_size: 256
    tau: 0.005
    gamma: 0.99
    train_freq: 1
    gradient_steps: 1
    net_arch:
    - 256
    - 256
    ent_coef: 0.01
    n_steps: 16
    cost_penalty_mu: 10.0
  ddpg:
    learning_rate: 0.001
    buffer_size: 100000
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
