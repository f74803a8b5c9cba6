# The seed's question at CPU scale: does RNN-MLP learn faster than MLP at gamma 0.84, does
# gamma 0.99 hurt, and 0.69 against 0.84 -- on Twinkle Twinkle (the right hand's 8 s piece),
# {mlp, rnn} x gamma {0.69, 0.84, 0.99} x 3 seeds = 18 trials of 20,000 steps each.
#
# Hardware: one 2-core machine (no GPU), about 6 CPU-hours in all (about 3 h of wall time with
# two trials at once). How it was sized: a short run of each encoder with these networks
# (64 x 64, an RNN of 64, batch 128, one torch thread, two runs at once on the 2 cores) ran
# 19-28 steps/s (mlp) and 12-34 steps/s (rnn) past the warm-up; at about 20 steps/s a trial's
# 20,000 steps take about 17 min, 18 trials about 5 CPU-hours, plus one evaluation episode
# every 1,000 steps. The networks are narrower than the seed's (256) so that the curves can
# move within that budget; the losses separate by gamma from the first updates, the returns
# may not at this length -- the report's intervals say which.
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
