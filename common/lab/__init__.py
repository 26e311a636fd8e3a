"""The roof: what composes the roles (master/, slave/, netem/, drives/) into runs and judges them.

The project has three layers and no import circle (the import-linter contracts in pyproject.toml;
tests/unit/test_layers.py runs them):

    roof    common.lab, benchmarks   the lockstep simulator and the free-motion calibration (which step both
                                     stations), runs, the recorder, metrics and verdicts, reports, sweeps, the
                                     viewer, the process harness of ``teleop demo``, the tests and benchmarks
                                     (harness/), the ``teleop`` command (cli.py, commands/)
    roles   master | slave | netem   one package per process, independent of each other
            drives                   the hardware boundary and the simulated motor, under master and slave
    floor   common (all but lab)     parameters, messages and codec, playout, stream gate, the force estimate
                                     shared by both sides, the real-time loop, transport

Each layer imports only the layers under it. The roof is a sub-package of ``common`` rather than a top-level
package because the required layout is ``master/ slave/ netem/ common/ tests/``; "lab" because it is the bench
the roles are put on: it builds them, steps or starts them, records and judges what they did. ``benchmarks``
is taken (the ``teleop bench`` measurements, which sit beside it on the roof).
"""
