# One image for every role (certs, router, netem, slave, master, recorder, viewer); docker-compose.yml picks
# the command. The base only needs python3 with venv (python:3.11-slim, or Debian 12's python3 + python3-venv,
# which .ci/compose-demo.sh builds with debootstrap where no registry is reachable).
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH

# A non-root user; /runs (recordings) and /certs (the certs service's output) are named volumes, which take
# this ownership when first created.
RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin teleop \
 && mkdir -p /runs /certs && chown teleop:teleop /runs /certs \
 && python3 -m venv /opt/venv

WORKDIR /opt/teleop
# The package from the checkout (every package of it: .dockerignore leaves out tests, CI, venvs and runs) with
# every extra (viewer, recording, certificates); wheels only, no compiler: the pure-Python build of the per-tick
# modules (TELEOP_PURE_PYTHON=1: setup.py does not run mypyc; the same source the compiled build is made of, and
# at 1 kHz the processes' per-tick work is a few percent of the period either way: `teleop bench cpu`, docs/realtime.md).
COPY . ./
RUN TELEOP_PURE_PYTHON=1 pip install '.[all]' && teleop --version && cd / && python -c "import common, master, slave, netem, drives"

USER teleop
# Zenoh router port (TLS), rerun web viewer (HTTP) and rerun gRPC.
EXPOSE 7447 9090 9876
CMD ["teleop", "--help"]
