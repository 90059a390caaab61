# Override for machines that reach no container registry or package index (this project's CI):
# the base image comes from docker/build-offline-base.sh (debootstrap), the Python packages from
# the wheels docker/download-wheels.sh put in docker/wheels/.
#
#   docker/build-offline-base.sh && docker/download-wheels.sh
#   docker compose -f compose.yaml -f docker/compose.offline.yaml up --build
services:
  router:
    build:
      context: .
      args:
        BASE: ${USV_BASE_IMAGE:-usv-ng-base:bookworm}
        PIP_ARGS: --no-index --find-links /wheels
