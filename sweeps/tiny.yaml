# A demonstration of the tooling, not a result: Twinkle Twinkle with tiny networks,
# {mlp, rnn} x 2 seeds x 2,000 steps (4 trials, about 3 min on a 2-core machine). Far too short
# for any claim; it shows what sweep and report write.
# Hardware: any machine with 2 CPU cores.
# Command:
#   ros2 run piano_policy sweep sweeps/tiny.yaml
#   ros2 run piano_policy report runs/sweeps/tiny
name: tiny
kind: train
base:
  piece: twinkle
  gamma: 0.84
  hidden_dims: [32, 32]
  recurrent_size: 32
  batch_size: 64
  warmup: 500
  eval_interval: 500
  checkpoint_interval: 500
  replay_capacity: 10000
axes:
  encoder: [mlp, rnn]
  seed: [0, 1]
budget:
  steps: 2000
resources: {num_cpus: 1, num_gpus: 0}
