# @package _global_
# No variant: EGR as the experiment (or the groups) configure it. The other options of this group
# are the variants the paper admits, each one change to the learned-model rewards
# (reward=egr and reward=nn; the functional form ignores them), swept together as
# `variant=none,stones_anywhere,eq4,sensors,alpha0,count_cap` (the paper profile's
# variants_tight sweep).
