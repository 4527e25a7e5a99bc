# The ablation of the paper's Table III: 4 variants x env1 / env2 x 3 training seeds = 24 training runs,
# each evaluated on the same 1000 scenarios (seed 0, those of the README's baseline rows).
#   fieldste sweep table3 --check            # list the trials
#   fieldste sweep table3 --ray auto         # run (or resume) on the cluster started with `ray start --head`
# storage must be a folder every node of the cluster reaches (an NFS mount); the table lands in
# <storage>/table3/summary.md.
name: table3
storage: runs/sweeps
variants: [sac, ig-sac, c-sac, cig-sac]
envs: [env1, env2]
seeds: [0, 1, 2]
episodes: 60000          # Table II: 60,000 training episodes
train_config: train      # the embedded training config (Table II values)
cpus_per_trial: 2        # a learner and a collector process
max_failures: 3          # retries of a trial whose node is lost (it resumes from its checkpoint)
evaluate:
  episodes: 1000
  seed: 0
