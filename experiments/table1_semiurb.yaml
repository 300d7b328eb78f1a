# Table I on SimBench 1-MV-semiurb--0-sw (116 buses, 2 x 40 MVA 110/20 kV transformers) with 20
# stations (issue 14, "What to show"; docs/networks.md "Table I on 1-MV-semiurb--0-sw").
# evsafe's training formulation and built-in hyperparameters (experiments/table1.yaml) except:
#   env.network: the SimBench net, radialised at its MV sectionalizer;
#   env.stations: a rule, 20 stations x 5 chargers (22 kW V2G, 13 kWp PV each) at the 20 weakest
#     buses (largest path resistance), residential sessions (the drivers' evening home charging,
#     in the evening peak of the base load);
#   env.base_load: network, every load on its own SimBench profile (the default on SimBench nets);
#   data.preset: stressed, for its TOU buy tariff (the stations are the rule above; the default preset
#     is stressed_spot since 2026-12-19, and this table was measured under TOU).
# The built-in budget (200 training days) took 5.2 (SAC) and 6.5 min (SACL) of one shared core here.
#   evsafe train --config experiments/table1_semiurb.yaml --algo sac --out /work/semiurb_runs
#   evsafe baseline uncontrolled --config experiments/table1_semiurb.yaml --out /work/semiurb_runs/uncontrolled
algo: sacl
seed: 0
env:
  network: 1-MV-semiurb--0-sw
  stations: {n_stations: 20, chargers_per_station: 5, placement: weakest, session_profile: residential}
  base_load: network
data:
  preset: stressed
