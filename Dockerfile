# One image for every part of the vessel: the Zenoh router and the four services.
#
#   docker build -t usv-ng .            then   docker run --rm usv-ng router|sensors|fusion|planner|monitor
#
# The standard build pulls python:3.11-slim and installs the dependencies from PyPI. Without a
# registry or index, docker/compose.offline.yaml sets BASE and PIP_ARGS instead (docs/docker.md).
ARG BASE=python:3.11-slim

# --- deps: a virtualenv with the dependencies of pyproject.toml (rebuilt only when it changes)
FROM ${BASE} AS deps
# Extra pip options, e.g. "--no-index --find-links /wheels" for docker/download-wheels.sh's wheels.
ARG PIP_ARGS=""
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
RUN python3 -m venv /opt/venv
COPY pyproject.toml /tmp/pyproject.toml
# Empty but for a README unless docker/download-wheels.sh ran; never reaches the final image.
COPY docker/wheels /wheels
RUN python3 -c "import tomllib; d = tomllib.load(open('/tmp/pyproject.toml', 'rb')); \
print('\n'.join(d['project']['dependencies']))" >/tmp/requirements.txt \
 && /opt/venv/bin/pip install $PIP_ARGS --requirement /tmp/requirements.txt \
 && find /opt/venv/lib -depth -type d -name tests -path '*/site-packages/*' -exec rm -rf {} + \
 && /opt/venv/bin/python -m pip uninstall --yes --quiet pip
# ^ the packages' own test suites (~70 MB: numba, scipy, matplotlib...) and pip: a service
#   needs neither; the compose smoke test runs every service on this image

# --- the image: base + venv + the project's source, run as an unprivileged user
FROM ${BASE}
LABEL org.opencontainers.image.title=usv-ng \
      org.opencontainers.image.description="USV navigation and guidance: Zenoh router and services" \
      org.opencontainers.image.licenses=BSD-3-Clause
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONPATH=/app \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    USV_MONITOR_LOG_DIR=/logs
# /logs is created here, owned by the user, so a fresh named volume mounted there is writable.
RUN useradd --uid 10001 --user-group --create-home --home-dir /home/usv --shell /usr/sbin/nologin usv \
 && mkdir /logs && chown usv:usv /logs
COPY --from=deps /opt/venv /opt/venv
WORKDIR /app
COPY schemas schemas
COPY usv usv
COPY services services
COPY scenarios scenarios
RUN python3 -m compileall -q /app
USER usv
# Alive and linked: the router listens, a service holds its connection to the router (/proc only).
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-m", "usv.healthcheck"]
ENTRYPOINT ["python", "-m", "usv"]
CMD ["--help"]
