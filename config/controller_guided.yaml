# Kinematic-law gains for `output.kind: ardusub-guided` (laid over config/controller.yaml; every
# key left out keeps the value there). With this output ArduSub's own GUIDED velocity loop follows
# V_c (AC_PosControl with ArduSub's default PSC_VELXY_P = 1.0, PSC_VELXY_I = 0.5: on a BlueROV2 a
# loop with a slow integrator-driven pole, ~0.2 rad/s, that lags the circle's rotating velocity
# by ~0.2 m/s). A stiffer outer loop takes that lag up: k_a 2 -> 4 and the shunting's passive
# decay A 4 -> 2 in x, y (small-error gain k_a B / A: 0.5/s -> 2/s). BB's bound on the correction,
# k_a (B_1 + B_2), grows with k_a: 8 m/s of headroom, far beyond what the thrusters give, so
# the inner loop's own limits (lean angle, thrust) bound the response.
# Use: control.gains: controller_guided.yaml. Measured: docs/ardusub.md (ardusub-guided).
kinematic:
  k_a: 4.0
  shunting:
    A: [2.0, 2.0, 4.0]
