# The demo on one docker host: router, relay (netem), slave, master, recorder and a web viewer, one container
# each from ./Dockerfile, secured: TLS with mutual TLS, a password per identity and the router's ACL; the
# certificates are made by the one-shot service `certs` into the volume `certs`. common/compose.py defines every
# command and health check (tests/deploy/test_compose.py checks this file against it; .ci/compose-demo.sh runs it).
#
#   docker-compose up -d            (Compose v1, e.g. Debian's docker-compose 1.29)
#   docker compose up -d            (Compose v2, the docker CLI plugin)
#   docker-compose ps               all services "healthy" after about 10-40 s
#   docker-compose logs viewer      the web viewer's address, with its data source in ?url=
#   docker-compose stop             the recorder writes series.parquet of the run
#   docker cp "$(docker-compose ps -q recorder)":/runs ./compose-runs && teleop report compose-runs/lab-*/
#   docker-compose down -v          removes the containers and the volumes (runs, certs)
#
# CPU: cpu_shares (the CFS weight when the cores are all busy) puts the loops (master, slave, netem) and the
# router ahead of the recorder and the viewer (common/compose.py's CPU_SHARES).
#
# Real-time scheduling: docker-compose.rt.yml (an override: -f docker-compose.yml -f docker-compose.rt.yml)
# raises RLIMIT_RTPRIO so that the non-root `teleop` user may take SCHED_FIFO; the engine must be allowed
# to raise rlimits (CAP_SYS_RESOURCE), so it is not in this file, which starts on any engine.
#
# Settings, from the environment or a .env file beside this one (defaults after ":-"):
#   TELEOP_SCENARIO      built-in scenario, or a scenario TOML under ./examples (mounted at /opt/teleop/examples)
#   TELEOP_EXPERIMENT    experiment id (keys under teleop/<id>/)
#   ROUTER_ENDPOINT      where the clients connect;  ROUTER_LISTEN  where the router listens (inside the network)
#   ROUTER_PORT          the router's TLS port, published on 127.0.0.1 of the docker host
#   TELEOP_OUT           where the recorder writes one directory per run, <experiment>-<UTC start> (volume runs)
#   TELEOP_KEEP_S        the recorder keeps the last this many seconds (segments rotated)
#   VIEWER_PORT          web viewer on http://127.0.0.1:<VIEWER_PORT>/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A<VIEWER_GRPC_PORT>%2Fproxy
#   VIEWER_GRPC_PORT     its gRPC proxy;  VIEWER_MEMORY_LIMIT  how much of the run it keeps for a viewer opened late

x-teleop: &teleop
  build: .
  image: teleop-mfc:latest
  init: true
  stop_signal: SIGTERM
  stop_grace_period: 30s
  volumes:
    - certs:/certs:ro
    - ./examples:/opt/teleop/examples:ro

x-health: &health
  interval: 5s
  timeout: 8s
  retries: 6
  start_period: 30s

services:
  certs:
    <<: *teleop
    command: ["sh", "-c", "set -e; if [ -f /certs/ca.pem ]; then echo 'certs: already made'; exit 0; fi; teleop certs /certs --hosts router,master,slave,netem,viz,recorder --days 365; teleop security users /certs --names master,slave,netem,viz,recorder; rm -f /certs/ca.key; echo 'certs: made, CA key removed'"]
    volumes:
      - certs:/certs
    restart: "no"

  router:
    <<: *teleop
    cpu_shares: 4096
    command: ["teleop", "router", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--listen", "${ROUTER_LISTEN:-tls/0.0.0.0:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/router.pem", "--tls-key", "/certs/router.key", "--mtls", "--users", "/certs/users.txt", "--acl"]
    depends_on:
      certs:
        condition: service_completed_successfully
    ports:
      - "127.0.0.1:${ROUTER_PORT:-7447}:7447"
    healthcheck:
      <<: *health
      test: ["CMD", "teleop", "alive", "router", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/viz.pem", "--tls-key", "/certs/viz.key", "--mtls", "--user", "viz", "--password-file", "/certs/viz.password", "--timeout", "3"]

  netem:
    <<: *teleop
    cpu_shares: 4096
    command: ["teleop", "netem", "${TELEOP_SCENARIO:-paper-contact-sine}", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--mode", "client", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/netem.pem", "--tls-key", "/certs/netem.key", "--mtls", "--user", "netem", "--password-file", "/certs/netem.password", "--link-start", "receipt"]
    depends_on:
      router:
        condition: service_healthy
    healthcheck:
      <<: *health
      test: ["CMD", "teleop", "alive", "netem", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/viz.pem", "--tls-key", "/certs/viz.key", "--mtls", "--user", "viz", "--password-file", "/certs/viz.password", "--timeout", "3"]

  recorder:
    <<: *teleop
    cpu_shares: 512
    command: ["teleop", "record", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--mode", "client", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/recorder.pem", "--tls-key", "/certs/recorder.key", "--mtls", "--user", "recorder", "--password-file", "/certs/recorder.password", "--scenario", "${TELEOP_SCENARIO:-paper-contact-sine}", "--out", "${TELEOP_OUT:-/runs}/{experiment}-{start}", "--keep-s", "${TELEOP_KEEP_S:-600}"]
    volumes:
      - certs:/certs:ro
      - runs:/runs
      - ./examples:/opt/teleop/examples:ro
    depends_on:
      router:
        condition: service_healthy

  slave:
    <<: *teleop
    cpu_shares: 4096
    command: ["teleop", "slave", "${TELEOP_SCENARIO:-paper-contact-sine}", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--mode", "client", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/slave.pem", "--tls-key", "/certs/slave.key", "--mtls", "--user", "slave", "--password-file", "/certs/slave.password", "--forever", "--latch-file", "${TELEOP_OUT:-/runs}/slave-latch.json"]
    depends_on:
      netem:
        condition: service_healthy
      recorder:
        condition: service_started
    volumes:
      - certs:/certs:ro
      - runs:/runs
      - ./examples:/opt/teleop/examples:ro
    healthcheck:
      <<: *health
      test: ["CMD", "teleop", "alive", "slave", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/viz.pem", "--tls-key", "/certs/viz.key", "--mtls", "--user", "viz", "--password-file", "/certs/viz.password", "--timeout", "3"]

  master:
    <<: *teleop
    cpu_shares: 4096
    command: ["teleop", "master", "${TELEOP_SCENARIO:-paper-contact-sine}", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--mode", "client", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/master.pem", "--tls-key", "/certs/master.key", "--mtls", "--user", "master", "--password-file", "/certs/master.password", "--forever"]
    depends_on:
      netem:
        condition: service_healthy
      slave:
        condition: service_healthy
      viewer:
        condition: service_healthy
    healthcheck:
      <<: *health
      test: ["CMD", "teleop", "alive", "master", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/viz.pem", "--tls-key", "/certs/viz.key", "--mtls", "--user", "viz", "--password-file", "/certs/viz.password", "--timeout", "3"]

  viewer:
    <<: *teleop
    cpu_shares: 256
    command: ["teleop", "viz", "--experiment", "${TELEOP_EXPERIMENT:-lab}", "--mode", "client", "--connect", "${ROUTER_ENDPOINT:-tls/router:7447}", "--tls-ca", "/certs/ca.pem", "--tls-cert", "/certs/viz.pem", "--tls-key", "/certs/viz.key", "--mtls", "--user", "viz", "--password-file", "/certs/viz.password", "--serve-web", "--bind", "0.0.0.0", "--web-port", "${VIEWER_PORT:-9090}", "--grpc-port", "${VIEWER_GRPC_PORT:-9876}", "--memory-limit", "${VIEWER_MEMORY_LIMIT:-256MiB}"]
    depends_on:
      router:
        condition: service_healthy
    ports:
      - "127.0.0.1:${VIEWER_PORT:-9090}:${VIEWER_PORT:-9090}"
      - "127.0.0.1:${VIEWER_GRPC_PORT:-9876}:${VIEWER_GRPC_PORT:-9876}"
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:${VIEWER_PORT:-9090}', timeout=5)"]
volumes:
  runs:
  certs:
