# One image for every role (router, netem, slave, master, viewer); docker-compose.yml picks the command.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# A non-root user; /runs is where the processes write their series and JSON at exit (a named volume).
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin teleop \
 && mkdir -p /runs && chown teleop:teleop /runs

WORKDIR /opt/teleop
# The package from the checkout (wheels only: no compiler needed).
COPY pyproject.toml README.md ./
COPY common ./common
COPY master ./master
COPY slave ./slave
COPY netem ./netem
COPY benchmarks ./benchmarks
COPY examples ./examples
RUN pip install . && teleop --version

USER teleop
# Zenoh router port, rerun web viewer (HTTP) and rerun gRPC.
EXPOSE 7447 9090 9876
CMD ["teleop", "--help"]
