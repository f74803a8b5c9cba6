# The seed paper's Figures 3-6 at full scale: Für Elise, MLP (RoboPianist) against RNN-MLP, at
# discount factors 0.69, 0.84 and 0.99, with 5 seeds each (the paper ran one), 5M steps each, the
# paper's networks (3 x 256, an RNN of 256, batch 256, 5000 warm-up steps, Adam 3e-4).
#
# Hardware: a GPU cluster's job: 30 trials, each one GPU and one CPU core. The seed reports more
# than 48 h for 5M steps of one run; here a trial on a 2-core CPU runs about 10 steps/s with these
# networks, i.e. about 6 days per trial. Not runnable on a laptop.
# Command (on the cluster's head node, with this workspace installed on every node):
#   ros2 run piano_policy sweep sweeps/seed_fig3_6.yaml --address auto
#   ros2 run piano_policy report runs/sweeps/seed_fig3_6
name: seed_fig3_6
kind: train
base:
  piece: fur_elise
  eval_interval: 10000            # the seed evaluates every 10,000 steps
  checkpoint_interval: 100000     # a killed trial loses at most 100K updates
  replay_capacity: 1000000
axes:
  encoder: [mlp, rnn]
  gamma: [0.69, 0.84, 0.99]
  seed: [0, 1, 2, 3, 4]
budget:
  steps: 5000000
resources: {num_cpus: 1, num_gpus: 1}
