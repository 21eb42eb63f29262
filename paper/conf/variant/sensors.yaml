# @package _global_
# The GP's input is the 8 sensor values (squashed), partners added to the rover channels,
# instead of [x, y, count]; 128 inducing points for the 8-D input.
reward:
  features:
    kind: sensors
model:
  n_inducing: 128
