# @package _global_
# uniform_tight with the sensor-density stone rule it set for every method until 2026-12-20:
# stepping stones only where the rover's largest POI-quadrant density is at least 1.3 (chosen on
# tuning seeds 1000-1002 with the EGR sparse GP; uniform_tight.yaml). The base of the variants
# ablation (profiles/ablations.yaml, variants_tight: variant=stones_anywhere turns it off).
defaults:
  - uniform_tight
reward:
  stones_near_pois: 1.3
