# Difference reward D_i = G(z) - G(z_{-i}) (paper eq. 1), with the functional form.
kind: d
