# Service + SITL vehicle + a Zenoh router on one network.
#   docker compose -f docker/compose.yaml up --build
# The SITL vehicle listens for MAVLink on udp 14551; the service talks to it and publishes on
# Zenoh through the router; `uuv-autopilot telemetry --connect tcp/<host>:7447` watches.
services:
  zenoh-router:
    image: eclipse/zenoh:1.0.0
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports: ["7447:7447"]

  sitl:
    build: {context: .., dockerfile: docker/Dockerfile}
    command: ["sim", "--listen", "0.0.0.0:14551", "--vehicle", "bluerov2", "-v"]

  autopilot:
    build: {context: .., dockerfile: docker/Dockerfile}
    depends_on: [sitl, zenoh-router]
    # The bundled config/service.yaml (inside the package). For your own YAML, mount it and set
    # UUV_AUTOPILOT_CONFIG, e.g.  volumes: ["./my-config:/config:ro"]
    #                             environment: {UUV_AUTOPILOT_CONFIG: /config}
    command:
      - run
      - --vehicle-address
      - sitl:14551
      - --zenoh-connect
      - tcp/zenoh-router:7447
      - --zenoh-listen
      - tcp/0.0.0.0:7448
