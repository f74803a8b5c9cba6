# The encoder comparison of [pianist]: the DAgger student of each encoder (MLP, RNN-MLP,
# GRU-MLP, attention) distilled from the expert on Twinkle Twinkle, 3 seeds each, at a budget
# that fits one core: 5 rounds of 4 episodes, 2,000 Adam steps a round. The report draws key F1
# (with precision and recall) against the teacher labels used, one point per round.
# Hardware: 12 trials, one CPU each: 1.7 CPU-hours in all, measured (GRU 15 CPU-min a trial,
# attention 10, RNN 6, MLP 3); on a Ray cluster one CPU each, the same file.
# Command:
#   ros2 run piano_policy sweep sweeps/encoders.yaml --max-parallel 1
#   ros2 run piano_policy report runs/sweeps/encoders
name: encoders
kind: distill
base:
  piece: twinkle
  episodes_per_round: 4
  updates_per_round: 2000
axes:  # seeds outermost: every encoder has a seed before any has three
  seed: [0, 1, 2]
  encoder: [mlp, rnn, gru, attention]
budget:
  rounds: 5
resources: {num_cpus: 1, num_gpus: 0}
