# The companion service (and, with another command, the SITL vehicle) in one image.
# A normal install: the bundled YAML (config/) ships inside the package as
# autopilot._bundled_config, so the image needs neither the source tree nor UUV_AUTOPILOT_CONFIG.
# To use your own configuration, mount a folder laid out like config/ and set
# UUV_AUTOPILOT_CONFIG=/that/folder (it replaces the bundled one), or pass
# `run --config /that/folder/service.yaml`.
#
# Three stages, one build:
#   service  the image itself (below);
#   blueos   the same image as a BlueOS extension: its labels, its config (docker/blueos/), root;
#            build it with `--target blueos` (docs/blueos.md);
#   (last)   the default target, what `docker build` and docker/compose.yaml get: `service`
#            unchanged, without the BlueOS labels.
FROM python:3.11-slim AS service
COPY pyproject.toml README.md /src/
COPY autopilot /src/autopilot
COPY sim /src/sim
COPY config /src/config
# Unset by default. For linux/arm/v7, where PyPI has no numpy/scipy wheels:
#   --build-arg PIP_EXTRA_INDEX_URL=https://www.piwheels.org/simple
ARG PIP_EXTRA_INDEX_URL
# `python -m autopilot.jit` compiles the kernels into the user's cache while the image is built,
# once for root (the blueos stage) and once for uuv: the service then starts without compiling.
RUN pip install --no-cache-dir /src \
 && python -m autopilot.jit \
 && rm -rf /src \
 && useradd --create-home uuv
USER uuv
RUN python -m autopilot.jit
# The service records into ./runs (recording.directory): a folder the user can write.
WORKDIR /home/uuv
# 14550/udp: MAVLink from the vehicle; 7447/tcp: Zenoh peer endpoint.
EXPOSE 14550/udp 7447/tcp
ENTRYPOINT ["uuv-autopilot"]
CMD ["run"]

# ---------------------------------------------------------------------------------------------
# The BlueOS extension (docs/blueos.md). BlueOS's Extensions Manager creates the container from
# the `permissions` label, which is a Docker Engine API ContainerCreate body:
#   - HostConfig.NetworkMode host: BlueOS's MAVLink router and its Zenoh router (zenohd, 7447)
#     run in the host's network namespace, and the endpoint docs/blueos.md creates is on the
#     host's loopback (127.0.0.1:14770); host networking also puts Zenoh (7448/tcp) and the
#     ground-station port (14771/udp) on the tether at the vehicle's address.
#   - ExposedPorts: the ports docker/blueos/service.yaml uses (tests/test_blueos_extension.py
#     checks they match). No PortBindings: Docker discards them under host networking.
#   - HostConfig.Binds: recordings persist under /usr/blueos/extensions/uuv-autopilot on the
#     vehicle (/data in the container).
# It runs as root: Docker creates a missing bind-mount folder as root, and BlueOS extensions
# run as root. `readme` is filled in by the build args OWNER and REPO (GitHub owner and name),
# in double quotes so that Docker expands them ('...' is literal); BlueOS replaces {tag} with
# the image's tag when it fetches the readme.
FROM service AS blueos
USER root
COPY docker/blueos/service.yaml /etc/uuv-autopilot/service.yaml
ARG OWNER=your-github-user
ARG REPO=uuv-autopilot
LABEL version="0.1.0"
LABEL permissions='\
{\
  "ExposedPorts": {\
    "7448/tcp": {},\
    "14770/udp": {},\
    "14771/udp": {}\
  },\
  "HostConfig": {\
    "NetworkMode": "host",\
    "Binds": ["/usr/blueos/extensions/uuv-autopilot:/data"]\
  }\
}'
LABEL authors='[\
  {\
    "name": "uuv-autopilot contributors",\
    "email": ""\
  }\
]'
LABEL company='{\
  "about": "Open-source companion autopilot for underwater vehicles beside ArduSub",\
  "name": "uuv-autopilot",\
  "email": ""\
}'
LABEL type="other"
LABEL tags='[\
  "navigation",\
  "control",\
  "autopilot",\
  "mavlink",\
  "zenoh"\
]'
LABEL description="Companion autopilot: the hybrid bioinspired tracking controller flies ArduSub over MAVLink, with Zenoh telemetry"
LABEL readme="https://raw.githubusercontent.com/${OWNER}/${REPO}/{tag}/docs/blueos.md"
LABEL links="{\
  \"source\": \"https://github.com/${OWNER}/${REPO}\",\
  \"documentation\": \"https://github.com/${OWNER}/${REPO}/blob/main/docs/blueos.md\",\
  \"support\": \"https://github.com/${OWNER}/${REPO}/issues\"\
}"
LABEL requirements="core >= 1.1"
WORKDIR /data
CMD ["run", "--config", "/etc/uuv-autopilot/service.yaml"]

# ---------------------------------------------------------------------------------------------
# The default target: the plain image, as before (docker build, docker/compose.yaml).
FROM service
