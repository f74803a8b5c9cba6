# The seed's question at CPU scale: does RNN-MLP learn faster than MLP at gamma 0.84, does
# gamma 0.99 hurt, and 0.69 against 0.84 -- on Twinkle Twinkle (the right hand's 8 s piece),
# {mlp, rnn} x gamma {0.69, 0.84, 0.99} x 3 seeds = 18 trials of 20,000 steps each.
#
# Hardware: one 2-core machine (no GPU). Measured: 2.9 CPU-hours of trial time in all, 1 h 42 min
# of wall time with two trials at once beside other work (mlp trials 4.5-14 min, rnn 6-20 min).
# It was sized from a short run of each encoder with these networks (64 x 64, an RNN of 64,
# batch 128, one torch thread): 12-34 steps/s per trial past the warm-up, two at once. The
# networks are narrower than the seed's (256) so that the curves can move within that budget.
# Results, with the verdicts: docs/results.md.
# Command:
#   ros2 run piano_policy sweep sweeps/cpu_seed_question.yaml --max-parallel 2
#   ros2 run piano_policy report runs/sweeps/cpu_seed_question
name: cpu_seed_question
kind: train
base:
  piece: twinkle
  hidden_dims: [64, 64]
  recurrent_size: 64
  batch_size: 128
  warmup: 1000
  eval_interval: 1000
  checkpoint_interval: 2000
  replay_capacity: 100000
# Seeds outermost, the seed's own gamma first: a sweep stopped part-way (and resumed later)
# has every configuration at equal seeds and the main comparison's trials first.
axes:
  seed: [0, 1, 2]
  gamma: [0.84, 0.99, 0.69]
  encoder: [mlp, rnn]
budget:
  steps: 20000
resources: {num_cpus: 1, num_gpus: 0}
