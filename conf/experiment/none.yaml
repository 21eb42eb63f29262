# @package _global_
# No experiment preset: the groups and fields as chosen.
