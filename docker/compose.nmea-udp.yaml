# Real sensors over UDP: the sensors service runs the NMEA 0183 driver and listens for
# sentences on UDP port 10110 (the usual NMEA-over-UDP port), published on the host.
#
#   docker compose -f compose.yaml -f docker/compose.nmea-udp.yaml up
#
# Point the GNSS receiver / multiplexer at the host's UDP port 10110. USV_NMEA_UDP_PUBLISH
# chooses the host address:port (default 127.0.0.1:10110, this machine only; use e.g.
# 0.0.0.0:10110 for a receiver on the boat's network). Other driver settings (nmea_date,
# retry_max_s, ...) go in docker/config/vessel.toml [sensors] or USV_SENSORS_* here.
services:
  sensors:
    environment:
      USV_SENSORS_DRIVER: nmea
      USV_SENSORS_NMEA_SOURCE: udp:0.0.0.0:10110
    ports:
      - "${USV_NMEA_UDP_PUBLISH:-127.0.0.1:10110}:10110/udp"
