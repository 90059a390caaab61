# The whole simulated vessel in containers: a Zenoh router and the four services, one image.
#
#   docker compose up                   (Compose v1: docker-compose up)
#
# No registry reachable? Build the base and wheels locally and add the offline override:
#   docker compose -f compose.yaml -f docker/compose.offline.yaml up --build   (docs/docker.md)
# Real sensors: add docker/compose.nmea-udp.yaml or docker/compose.nmea-serial.yaml.
# Works with Compose v2 and with the standalone docker-compose 1.29 (no top-level `name:`).
#
# Settings: USV_SETTINGS points every service at docker/config/vessel.toml (mounted read-only at
# /config); the environment (USV_<SERVICE>_<SETTING>) overrides the file, per service below.
# Recordings: the monitor writes MCAP to /logs, the named volume `logs` (docs/docker.md).
# Shore tools on the host connect to tcp/127.0.0.1:7447 (USV_ROUTER_PUBLISH changes it).

x-service: &service
  image: ${USV_IMAGE:-usv-ng:latest}
  restart: unless-stopped
  stop_grace_period: 5s  # services exit within 2 s of SIGTERM
  depends_on:
    router:
      condition: service_healthy
  volumes:
    - ./docker/config:/config:ro

x-env: &env
  USV_ZENOH_CONNECT: tcp/router:7447
  USV_SETTINGS: /config/vessel.toml
  USV_NAMESPACE: ${USV_NAMESPACE:-}

services:
  router:
    build:
      context: .
    image: ${USV_IMAGE:-usv-ng:latest}
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    restart: unless-stopped
    stop_grace_period: 5s
    healthcheck:
      # The services wait for a healthy router; Docker 20.10 runs the first check one interval
      # after start, so a short interval here starts the vessel sooner (the check costs ~20 ms).
      interval: 3s
      start_period: 20s
    ports:
      # host address:port for shore tools; 127.0.0.1 keeps it on this machine. Set e.g.
      # USV_ROUTER_PUBLISH=0.0.0.0:7447 to reach it from the boat's network.
      - "${USV_ROUTER_PUBLISH:-127.0.0.1:7447}:7447"

  sensors:
    <<: *service
    command: ["sensors"]
    environment:
      <<: *env
      # Passed through when set in the shell: simulation speed, e.g. 10 (default 1 = real time).
      USV_SENSORS_SPEED_FACTOR:
      # Start when these are alive, keep pace with the planner (docs/sensors.md, Closed loop);
      # set USV_SENSORS_LOCKSTEP_WITH= (empty) in the shell to run free.
      USV_SENSORS_LOCKSTEP_WITH: ${USV_SENSORS_LOCKSTEP_WITH-fusion,planner,monitor}

  fusion:
    <<: *service
    command: ["fusion"]
    environment:
      <<: *env

  planner:
    <<: *service
    command: ["planner"]
    environment:
      <<: *env

  monitor:
    <<: *service
    command: ["monitor"]
    environment:
      <<: *env
      USV_MONITOR_LOG_DIR: /logs
    volumes:
      - ./docker/config:/config:ro
      - logs:/logs

volumes:
  logs:
