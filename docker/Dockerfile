# The companion service (and, with another command, the SITL vehicle) in one image.
# A normal install: the bundled YAML (config/) ships inside the package as
# autopilot._bundled_config, so the image needs neither the source tree nor UUV_AUTOPILOT_CONFIG.
# To use your own configuration, mount a folder laid out like config/ and set
# UUV_AUTOPILOT_CONFIG=/that/folder (it replaces the bundled one), or pass
# `run --config /that/folder/service.yaml`.
FROM python:3.11-slim
COPY pyproject.toml README.md /src/
COPY autopilot /src/autopilot
COPY sim /src/sim
COPY config /src/config
RUN pip install --no-cache-dir /src \
 && rm -rf /src \
 && useradd --create-home uuv
USER uuv
# The service records into ./runs (recording.directory): a folder the user can write.
WORKDIR /home/uuv
# 14550/udp: MAVLink from the vehicle; 7447/tcp: Zenoh peer endpoint.
EXPOSE 14550/udp 7447/tcp
ENTRYPOINT ["uuv-autopilot"]
CMD ["run"]
