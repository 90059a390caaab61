# Real sensors through gpsd on the host: the sensors service runs the gpsd driver and connects
# to the host's gpsd (port 2947) through Docker's host gateway.
#
#   docker compose -f compose.yaml -f docker/compose.gpsd.yaml up
#
# gpsd must listen where the container can reach it: start it with -G (all addresses) or on the
# docker bridge's address, and keep port 2947 firewalled from other networks.
services:
  sensors:
    environment:
      USV_SENSORS_DRIVER: gpsd
      USV_SENSORS_GPSD_HOST: host.docker.internal
      USV_SENSORS_GPSD_PORT: ${USV_GPSD_PORT:-2947}
    extra_hosts:
      - "host.docker.internal:host-gateway"
