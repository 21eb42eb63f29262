# Every rover learns from the system reward G.
kind: g
