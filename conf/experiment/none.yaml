# @package _global_
# No experiment preset: the schema's defaults (env=uniform with T = 50, 200 iterations, the
# optimism's std in absolute units), with the groups and fields as chosen.
