# @package _global_
# Eq. 4: both terms of each difference from the model, G_hat(z) - G_hat(z_-i) and
# (G_hat'(z_+n) - G_hat(z)) / n, instead of eqs. 11-12's broadcast G(z) minus a model term.
reward:
  estimated_g: true
