# Real sensors on a serial port: the sensors service runs the NMEA 0183 driver on the host's
# device, mapped into the container as /dev/nmea0.
#
#   USV_NMEA_DEVICE=/dev/ttyUSB0 USV_NMEA_BAUD=4800 \
#       docker compose -f compose.yaml -f docker/compose.nmea-serial.yaml up
#
# The container's user is not root: it joins the group that owns the device on the host,
# USV_SERIAL_GID (default 20, Debian's and Ubuntu's dialout; `stat -c %g /dev/ttyUSB0` tells).
# Prefer a stable name such as /dev/serial/by-id/usb-... for USV_NMEA_DEVICE. The driver
# reopens the device when it comes back (retry_max_s).
services:
  sensors:
    environment:
      USV_SENSORS_DRIVER: nmea
      USV_SENSORS_NMEA_SOURCE: serial:/dev/nmea0
      USV_SENSORS_NMEA_BAUD: ${USV_NMEA_BAUD:-4800}
    devices:
      - "${USV_NMEA_DEVICE:-/dev/ttyUSB0}:/dev/nmea0"
    group_add:
      - "${USV_SERIAL_GID:-20}"
