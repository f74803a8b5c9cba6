# The encoder comparison of [pianist] again, with the students' noise on their joint inputs
# (distill --joint-noise 1.0, which stops a student copying its pose and is how the Für Elise
# and D major players train): the DAgger student of each encoder (MLP, RNN-MLP, GRU-MLP,
# attention) distilled from the expert on Twinkle Twinkle, 3 seeds each, at the budget of
# encoders.yaml: 5 rounds of 4 episodes, 2,000 Adam steps a round. The report draws key F1
# (with precision and recall) against the teacher labels used, one point per round.
# Hardware: 12 trials, one CPU each, about 1.7 CPU-hours in all.
# Command:
#   ros2 run piano_policy sweep sweeps/encoders_joint_noise.yaml --max-parallel 2
#   ros2 run piano_policy report runs/sweeps/encoders_joint_noise
name: encoders_joint_noise
kind: distill
base:
  piece: twinkle
  episodes_per_round: 4
  updates_per_round: 2000
  joint_noise: 1.0
axes:  # seeds outermost: every encoder has a seed before any has three
  seed: [0, 1, 2]
  encoder: [mlp, rnn, gru, attention]
budget:
  rounds: 5
resources: {num_cpus: 1, num_gpus: 0}
