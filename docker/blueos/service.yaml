# The companion service as a BlueOS extension (docs/blueos.md): `uuv-autopilot run --config
# /etc/uuv-autopilot/service.yaml` in the image's `blueos` stage (docker/Dockerfile). Same keys
# and validation as config/service.yaml; what differs is marked BlueOS. The ports here are the
# ones the image's `permissions` label declares (tests/test_blueos_extension.py checks them).
# BlueOS starts extensions at boot: this config neither arms nor disarms the vehicle.
vehicle: bluerov2                 # config/vehicles/<name>.yaml: hydrodynamics and thrusters

mavlink:
  # BlueOS: the MAVLink endpoint to create in BlueOS (MAVLink Endpoints page): type UDP Client,
  # IP 127.0.0.1, port 14770. BlueOS's router sends to it and we answer whoever sent.
  url: udpin:127.0.0.1:14770
  # source_system: default by output.kind: 255 = the vehicle's SYSID_MYGCS (MAV_GCS_SYSID) for
  # the stick/RC kinds; vehicle_sysid for ardusub-guided.
  source_component: 191           # MAV_COMP_ID_ONBOARD_COMPUTER
  vehicle_sysid: 1
  # signing: {key_hex: <64 hex digits>}   or   {passphrase: "..."}
  heartbeat_timeout: 300.0        # BlueOS: the autopilot may start after us (then exit 1; BlueOS restarts us)
  link_timeout: 3.0               # s without a vehicle heartbeat = link lost
  # BlueOS: a ground station can fly through the service here (the vehicle's address, e.g.
  # 192.168.2.2:14771), which lets the service arbitrate the pilot's sticks (docs/blueos.md).
  gcs_listen: 0.0.0.0:14771
  gcs_timeout: 3.0                # s without the GCS's heartbeat (once seen) = topside lost
  gcs_loss_action: neutral        # neutral (hold, go quiet so ArduSub's GCS failsafe acts) | continue
  streams:                        # Hz, requested with SET_MESSAGE_INTERVAL
    ATTITUDE: 50
    LOCAL_POSITION_NED: 25
    ODOMETRY: 25
    SYS_STATUS: 1
    SCALED_PRESSURE2: 10          # the Bar30 depth sensor: control.depth's depth filter
  min_rates:                      # Hz: below this the estimator is starved -> neutral thrust
    ATTITUDE: 10
    LOCAL_POSITION_NED: 5

control:
  rate: 100.0                     # Hz on the vehicle's clock
  state_trigger: true             # a cycle runs once the state crossing its deadline is in (the timer as fallback)
  state_spin: 0.0                 # s polled around an expected state instead of sleeping; 0 here: the vehicle's CPU is shared (video, BlueOS), 0.002 trims the latency for up to 10 % of a core
  controller: BB+BSMC             # KIN+DYN: CB|BB + SMC|SAT|BSMC
  gains: controller.yaml          # bundled config/ (or an absolute path, e.g. under /data)
  estimator: estimator_vehicle.yaml
  allocation: allocation.yaml
  depth: "off"                    # off | 4dof (MANUAL) | depth-hold (ALT_HOLD, the pilot selects it); a path with z
  water_density: 997.0            # kg/m^3: fresh 997; set about 1025 for sea water
  surface_pressure: null          # Pa; null = the first samples (start the extension at the surface)
  realtime_priority: 0            # 1..99: the loop under SCHED_FIFO (BlueOS extensions run as root); 0 = off
  cpu_wake_latency: null          # s: hold the CPUs to idle states this quick to leave while running (BlueOS extensions run as root; it costs power); 0 = polling idle; null = no request

output:
  kind: ardusub-manual            # ardusub-manual | ardusub-rc | ardusub-passthrough | ardusub-guided
  pilot_gain: 0.5                 # must equal the vehicle's JS_GAIN_DEFAULT (and the current gain)
  passthrough_channels: [9, 10, 11, 12, 13, 14]   # RC channel of motor 1..n (ardusub-passthrough)
  arm: false                      # BlueOS: the pilot arms; an operator `engage` starts the laws
  disarm_on_exit: false           # BlueOS: stopping or updating the extension must not disarm
  pilot_dead_band: 0.05           # fraction of full stick: a pilot stick beyond it takes control
  shaping:                        # wrench low-pass / rate limit (autopilot/core/shaping.py); off
    time_constant: 0.0
    rate_limit: []
  alt_hold:                       # must equal the vehicle's PILOT_SPEED_UP/DN, THR_DZ, ACRO_YAW_P
    pilot_speed_up: 500.0
    pilot_speed_dn: 0.0
    thr_dz: 100
    acro_yaw_p: 3.375

mission:
  path: paper_circle              # config/paths/<name>.yaml or a file (e.g. /data/my_path.yaml)
  frame: relative                 # BlueOS: relative to the pose at engage, not the EKF origin

safety:
  state_timeout: 0.5              # s without a fresh accepted measurement -> neutral thrust
  geofence: {enabled: true, x: [-100.0, 100.0], y: [-100.0, 100.0]}   # NED m; latches until cleared

telemetry:
  enabled: true
  required: false                 # BlueOS: fly on without Zenoh rather than not at all (said in the status)
  prefix: uuv/bluerov2
  mode: peer
  # BlueOS: on the tether at the vehicle's address (topside: `uuv-autopilot telemetry --connect
  # tcp/192.168.2.2:7448`). Not 7447: BlueOS's own Zenoh router (zenohd) listens there.
  listen: [tcp/0.0.0.0:7448]
  # BlueOS: join the Zenoh router that recent BlueOS versions run (zenohd); without one the
  # session still opens and retries.
  connect: [tcp/127.0.0.1:7447]
  encoding: json
  # Operator commands stay off until operators are named and can log in (docs/telemetry.md,
  # docs/blueos.md): put a usrpwd dictionary file in /data and name the operators here.
  operators: []
  command_rate: 5.0
  command_burst: 10

recording:
  directory: /data/runs           # BlueOS: /usr/blueos/extensions/uuv-autopilot/runs on the vehicle
  tlog: true
  cycle_log: true
  mcap: true                      # flight.mcap: typed channels for Foxglove (docs/telemetry.md)

foxglove:
  # Foxglove live view: off. To serve it on the tether, set e.g. 0.0.0.0:8765 and add
  # "8765/tcp" to the permissions' ExposedPorts (the test checks they match).
  listen: ""

sitl:
  lockstep: false                 # a real vehicle: never true (only against `sim --lockstep`)
  lockstep_timeout: 2.0           # s wall; only with lockstep
