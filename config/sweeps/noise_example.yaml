# BSMC's chattering against SMC's with the paper's noise, over two noise seeds and two SMC gains
# (uuv-autopilot sweep noise_example; format: sim/sweep.py). With noise every batch of `batch`
# starts has its own noise stream, so the numbers depend on `batch` (never on the cluster).
laws: [BB+SMC, BB+BSMC]
paths: [circle]
vehicles: 10
radius: 5.0
duration: 30.0
settle: 15.0
batch: 5
seeds: [0]
noise_seeds: [1, 2]
grid:
  dynamic.smc.k: [[2.0, 2.0, 0.2], [1.0, 1.0, 0.1]]   # N, N, N m
