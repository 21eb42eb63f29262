# Exact GP over a window of the latest 1000 points per agent (own cached Cholesky).
kind: exact
capacity: 1000
policy: window
