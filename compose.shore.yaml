# The shore endpoint for the containerised vessel: TLS + user/password + access control on
# port 7448, beside the vessel's plain internal endpoint (docs/shore.md).
#
#   usv shore-keys shore-keys --router-dir /keys --host <boat's name or address>
#   USV_UID=$(id -u) USV_GID=$(id -g) \
#     docker compose -f compose.yaml -f compose.shore.yaml up
#
# The key files are 0600 and owned by whoever ran `usv shore-keys`, so the router runs as that
# user (USV_UID/USV_GID; default the image's usv user, 10001). The services are unchanged: they
# keep connecting to tcp/router:7447 on the compose network, which is not published beyond the
# host's loopback. Keys made for a namespace: `usv shore-keys ... --namespace $USV_NAMESPACE`.

services:
  router:
    user: "${USV_UID:-10001}:${USV_GID:-10001}"
    environment:
      USV_SHORE_ROUTER_CONFIG: /keys/router-shore.json5
    volumes:
      - ${USV_SHORE_KEYS:-./shore-keys}:/keys:ro
    ports:
      # where shore users connect; the shore endpoint is the one to expose to the boat's network
      - "${USV_SHORE_PUBLISH:-0.0.0.0:7448}:7448"
