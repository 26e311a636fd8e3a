"""The operator console: a person at the master, through a browser (``teleop console``).

    bridge   the console's zenoh session: a person's target samples to the master, e-stop and arm as station
             ``console``, live delay-profile switches at the relay, and the live view assembled from the
             processes' telemetry, the slave's (delayed) states and the peers' liveliness
    server   HTTP for the page and a WebSocket for its input and view, bounded and loopback by default
    static/  the page: plain HTML, CSS and JavaScript, no build step, no CDN

The master turns the samples into its 1 kHz target (master/operator_input.py).
"""
