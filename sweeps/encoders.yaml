# The encoder comparison: MLP, RNN-MLP, GRU-MLP and attention (the seed's future work), 3 seeds
# each, at the seed's gamma 0.84, on Twinkle Twinkle.
#
# For now these are train trials (DroQ from scratch); they are to become distill trials (the
# DAgger student of each encoder) when the distill command lands: only `kind` and the base
# fields change, the axes stay.
# Hardware: 12 trials; on one 2-core machine an estimated 4 CPU-hours at this budget (the attention
# encoder is the slowest); on a Ray cluster one CPU each.
# Command:
#   ros2 run piano_policy sweep sweeps/encoders.yaml --max-parallel 2
#   ros2 run piano_policy report runs/sweeps/encoders
name: encoders
kind: train
base:
  piece: twinkle
  gamma: 0.84
  hidden_dims: [64, 64]
  recurrent_size: 64
  attention_size: 32
  attention_heads: 2
  batch_size: 128
  warmup: 1000
  eval_interval: 1000
  checkpoint_interval: 2000
  replay_capacity: 100000
axes:
  encoder: [mlp, rnn, gru, attention]
  seed: [0, 1, 2]
budget:
  steps: 20000
resources: {num_cpus: 1, num_gpus: 0}
