# CIG-SAC training config: Table II of the paper, then fieldste's choices (docs/conventions.md, "Learning").
# `fieldste train --config fieldste/configs/train.yaml` equals the built-in defaults (a test pins that).
# Table II
hidden1: 256              # first fully connected layer
hidden2: 64               # second fully connected layer
lr: 0.0003                # actor, critics (and temperature)
curiosity_lr: 0.0001      # curiosity network
buffer_size: 100000       # replay buffer
batch_size: 256           # minibatch
curiosity_epsilon: 0.2    # eq. 18
gamma: 0.99
tau: 0.005
eta: 2.5                  # eq. 24
# fieldste's choices
action: direction         # 2-D tanh-squashed direction, heading = atan2(y, x); or "heading" (1-D, pi tanh)
target_entropy: null      # null = -(action dimension) = -2
init_alpha: 0.2
curiosity_features: 64    # size of phi(s)
intrinsic_norm: true      # r_i divided by a running RMS (EMA)
intrinsic_norm_momentum: 0.01
updates_per_step: 0.125   # one gradient update per 8 env-steps (scenario steps)
warmup_steps: 5000        # env-steps of the warm-up policy before the actor acts and learning starts
warmup_policy: random     # or infotaxis
n_particles: 2000         # training filter; evaluation always uses the env's 2000
envs: 16                  # parallel scenarios B
chunk_steps: 8            # batch steps per collector <-> learner exchange (8 x 16 = 128 env-steps)
checkpoint_minutes: 5.0
log_every_episodes: 100
progress_seconds: 10.0
