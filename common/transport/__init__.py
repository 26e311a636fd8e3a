"""Zenoh plumbing of the real-time processes, one concern per module, each imported by name where it is used
(``from common.transport.endpoint import Endpoint``): this package re-exports nothing, so a reader and the
import checks (tests/unit/test_layers.py) see every real import, and a light command (``teleop alive``, a docker
health check) pays only for the modules it names.

    keys        every key expression, its payload bound and QoS (Keys, payload_limit, qos, ROLES)
    config      zenoh.Config: safe defaults underneath --zenoh-config, limits, TLS/auth, exposure warning
    args        the shared command-line options and what they build (config_from_args, ...)
    inbox       bounded inboxes drained by the loops (Inbox, ChannelInbox, KeyedInbox)
    liveliness  PeerWatch, AliveFlag (the loops' per-tick "peers alive")
    endpoint    Endpoint (a session, and one for telemetry in client mode: QoS publishers, inboxes, liveliness,
                clean close), StopFlag
    telemetry   TelemetryBatcher: batches handed to a writer thread (encode, publish, spool)
    spool       RowSpool: crash-safe append-only rows file
    outputs     write_run_outputs, write_json, recover_outputs

Key expressions (all under ``teleop/<experiment-id>/``) are listed in :mod:`common.transport.keys`. With
``--direct`` master and slave publish straight to ``command`` / ``state`` (no relay, no added delay).
"""
