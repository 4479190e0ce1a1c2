# State estimator (autopilot/estimation): KF on the kinematics, EKF on the dynamics.
# Tuned for the service on a real vehicle (BlueROV2) and the SITL vehicle, NOT the paper's study:
# the process noise covers what the model does not know (thruster lag, latency, unmodelled
# hydrodynamics); with the paper's tiny values (config/estimator.yaml) good fixes are gated as
# outliers as soon as the vehicle manoeuvres, and the heading estimate lags the vehicle.
# Write numbers with a dot (1.0e-5): YAML 1.1 reads "1e-5" as a string.

process_noise:
  # The variances below are added once per `period` seconds (the paper's sample time, 0.01 s);
  # for a prediction over dt the filters add variance * dt / period (a random walk).
  period: 0.01                          # s
  pose: [1.0e-4, 1.0e-4, 1.0e-4]        # x, y (m^2, NED), psi (rad^2) per period
  velocity: [1.0e-2, 1.0e-2, 1.0e-2]    # u, v ((m/s)^2, body FRD), r ((rad/s)^2) per period

measurement_noise:
  # Variance of one measurement (a Measurement's own `variance` overrides these).
  position: [1.0e-3, 1.0e-3]            # x, y (m^2, NED): ArduSub EKF3 local position
  heading: 1.0e-4                       # psi (rad^2): AHRS yaw, about 0.6 deg
  body_velocity: [1.0e-3, 1.0e-3]       # u, v ((m/s)^2, body FRD, DVL)
  yaw_rate: 1.0e-4                      # r ((rad/s)^2): gyro

gating:
  # Chi-square gate on the squared Mahalanobis distance of the innovation (dimensionless):
  # 18.42 = chi2(2 dof) at p = 0.9999, 15.13 = chi2(1 dof) at p = 0.9999.
  position: 18.42
  heading: 15.13
  body_velocity: 18.42
  yaw_rate: 15.13
  # After this many consecutive gated measurements of one kind, the next one that is gated
  # re-initialises that part of the state from the measurement (the vehicle really moved).
  max_consecutive_rejections: 5
  # ...and only when those gated fixes span at least this long (s of vehicle time) and agree
  # with each other: a burst of spoofed or fuzzed fixes does not move the estimate.
  min_reinit_time: 1.0

initial:
  # Covariance given to the velocity when the filter starts from a position + heading fix
  # (velocity set to 0): u, v ((m/s)^2), r ((rad/s)^2).
  velocity_variance: [1.0, 1.0, 0.25]

prediction:
  max_step: 0.05                        # s, longest RK4 sub-step of a prediction
  max_gap: 5.0                          # s, a measurement later than this after the last one
                                        #    resets the filters; estimate_at predicts at most this far
  # The kinematic KF takes the EKF's velocity as its input; the velocity error is not white.
  # It is modelled as white noise of variance P_nu * 2 * correlation_time per second of
  # prediction (the integral of an exponentially correlated error; see kinematic_kf.py).
  # Tuned, not from the paper: 0.05 s gives a consistent KF (NEES) with the paper's noise.
  velocity_error_correlation_time: 0.05  # s
