# @package _global_
# No variant: EGR as the experiment and the method configure it. The other options of this group
# are the variants the paper admits, each one change to the learned-model rewards (the EGR
# methods and nn; the functional form ignores them; a method's own settings win over a
# variant's, as the method comes after it), swept together as
# `variant=none,stones_anywhere,eq4,sensors,alpha0,count_cap` (the ablations profile's
# variants_tight sweep).
