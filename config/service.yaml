# The companion service (`uuv-autopilot run --config config/service.yaml`). Every key is
# validated at start: an unknown key or a bad value stops the service with the file, the key
# and what was expected. Command-line flags of `run` override the matching keys.
vehicle: bluerov2                 # config/vehicles/<name>.yaml: hydrodynamics and thrusters

mavlink:
  url: udpout:127.0.0.1:14550     # udpout:HOST:PORT (we talk first) | udpin:HOST:PORT (we bind)
  # source_system: our sysid. Default by output.kind: 255 = the vehicle's SYSID_MYGCS for the
  # stick/RC kinds (ArduSub drops their messages from others); vehicle_sysid for ardusub-guided.
  source_component: 191           # MAV_COMP_ID_ONBOARD_COMPUTER
  vehicle_sysid: 1
  # signing: {key_hex: "<64 hex digits>"}   or   {passphrase: "..."}   (uuv-autopilot keygen, setup-signing)
  heartbeat_timeout: 30.0         # s to wait for the vehicle's first heartbeat
  link_timeout: 3.0               # s without a vehicle heartbeat = link lost
  gcs_listen: ""                  # HOST:PORT: route a ground station through the service ("" = off; run --gcs-listen)
  gcs_timeout: 3.0                # s without the GCS's heartbeat (once seen) = topside lost
  gcs_loss_action: neutral        # neutral (hold, go quiet so ArduSub's GCS failsafe acts) | continue
  streams:                        # Hz, requested with SET_MESSAGE_INTERVAL
    ATTITUDE: 50
    LOCAL_POSITION_NED: 25
    ODOMETRY: 25
    SYS_STATUS: 1
    SCALED_PRESSURE2: 10          # the depth sensor (Bar30): control.depth's depth filter
  min_rates:                      # Hz: below this the estimator is starved -> neutral thrust
    ATTITUDE: 10                  # (measurement_rate_low); a stream under 90% of its asked rate
    LOCAL_POSITION_NED: 5         # is asked for again (a GCS's REQUEST_DATA_STREAM resets them)

control:
  rate: 100.0                     # Hz on the vehicle's clock
  state_trigger: true             # a cycle runs once the state crossing its deadline is in (the timer as fallback); false: timer only
  state_spin: 0.002               # s: poll the socket this window around an expected state instead of sleeping (the datagram need not wait for a wake-up); 0 = off
  controller: BB+BSMC             # KIN+DYN: CB|BB + SMC|SAT|BSMC
  gains: controller.yaml          # relative to config/ (or an absolute path)
  estimator: estimator_vehicle.yaml   # tuned for a real vehicle; estimator.yaml has the paper's values
  allocation: allocation.yaml
  depth: "off"                    # off | 4dof (heave force as throttle, MANUAL) | depth-hold (ArduSub's ALT_HOLD); needs a path with z
  water_density: 997.0            # kg/m^3 for the pressure depth: fresh 997, sea about 1025
  surface_pressure: null          # Pa at the surface; null = the first pressure samples (start at the surface)
  realtime_priority: 0            # 1..99: the loop's thread under SCHED_FIFO (Linux, root or CAP_SYS_NICE); 0 = the OS's scheduling
  cpu_wake_latency: null          # s: hold the CPUs to idle states this quick to leave while running (Linux PM QoS, needs root); 0 = polling idle; null = no request

output:
  kind: ardusub-manual            # ardusub-manual | ardusub-rc | ardusub-passthrough | ardusub-guided
  pilot_gain: 0.5                 # ArduSub's joystick gain (JS_GAIN_DEFAULT) applied to MANUAL_CONTROL
  passthrough_channels: [9, 10, 11, 12, 13, 14]   # RC channel of motor 1..n (ardusub-passthrough)
  # mode: ArduSub mode set at start; default by output.kind: MANUAL, GUIDED for ardusub-guided
  arm: true                       # arm at start
  disarm_on_exit: true
  pilot_dead_band: 0.05           # fraction of full stick: a pilot stick beyond it takes control
  shaping:                        # wrench low-pass / rate limit before allocation (autopilot/core/shaping.py)
    time_constant: 0.0            # s; 0 = off (a T200 spins up in about 0.1 s)
    rate_limit: []                # N/s, N/s, N m/s; [] = off. Both off: the tuned estimator keeps the
                                  # wrench smooth by itself (docs/smoothness.md)
  alt_hold:                       # the vehicle's ALT_HOLD stick parameters (control.depth: depth-hold)
    pilot_speed_up: 500.0         # cm/s, PILOT_SPEED_UP
    pilot_speed_dn: 0.0           # cm/s, PILOT_SPEED_DN (0 = PILOT_SPEED_UP)
    thr_dz: 100                   # THR_DZ (throttle control units around mid stick)
    acro_yaw_p: 3.375             # ACRO_YAW_P (yaw rate cdeg/s per cdeg of yaw stick)

mission:
  path: paper_circle              # config/paths/<name>.yaml or a file
  frame: absolute                 # absolute (NED as given) | relative (to the pose at engage)

safety:
  state_timeout: 0.5              # s without a fresh accepted measurement -> neutral thrust
  geofence: {enabled: true, x: [-100.0, 100.0], y: [-100.0, 100.0]}   # NED m; latches until cleared

telemetry:
  enabled: true
  required: true                  # Zenoh cannot start (port in use, bad TLS file): stop (true) or fly on without it, saying so (false)
  prefix: uuv/bluerov2
  mode: peer
  listen: [tcp/127.0.0.1:7447]
  connect: []
  encoding: json
  # Operator commands (pause, resume, engage, clear_geofence, arm, disarm) are OFF until operators
  # are named and can log in (docs/telemetry.md): usrpwd: {dictionary_file: FILE} + operators: [alice],
  # or mutual TLS (tls: {enable_mtls: true, ...}, a tls/ listen endpoint) + operator_certs: [CN].
  operators: []
  command_rate: 5.0               # commands/s admitted (token bucket), excess refused and counted
  command_burst: 10

recording:
  directory: runs                 # a time-stamped folder is made inside; "" = no recording
  tlog: true
  cycle_log: true
  mcap: true                      # flight.mcap: typed channels for Foxglove (docs/telemetry.md)

foxglove:
  listen: ""                      # live view, e.g. 127.0.0.1:8765 (run --foxglove); "" = off

sitl:
  lockstep: false                 # true only against `sim --lockstep`: vehicle time is driven by our setpoints (run --lockstep)
  lockstep_timeout: 2.0           # s wall: no step from a lock-stepped SITL for this long = it is dead (timer cycles)
