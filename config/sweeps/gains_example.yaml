# An example sweep (uuv-autopilot sweep gains_example; format: sim/sweep.py). Each point of the
# grid is a Monte Carlo: `vehicles` starts per path drawn from the point's seed, every law flying
# all of them. 3 gains x 1 seed x 1 noise seed = 3 points x 2 paths x 2 laws x 20 starts.
laws: [BB+SMC, BB+BSMC]
paths: [straight, circle]
vehicles: 20            # starts per point and path
radius: 10.0            # m, disc of start positions around the path's start
duration: 40.0          # s per run
dt: 0.01                # s
settle: 20.0            # s, start of the after-settle RMSE
batch: 10               # vehicles per task (the unit of work sent to a worker)
seeds: [0]              # seeds of the start draw
noise_seeds: [null]     # null: noiseless; an integer: the paper's noise, seeded per batch
vehicle: paper_uuv
gains: null             # base gains YAML (null: config/controller.yaml)
grid:                   # dotted keys of config/controller.yaml, each a list of values
  kinematic.k_a: [1.0, 2.0, 4.0]   # 1/s, position gain
