"""The process harness of the roof: real processes started, tick 0 fixed, stopped (:mod:`.processes`), and one
whole demo run with its summary and the simulator's figures on the same run (:mod:`.demo_run`). ``teleop demo``,
``teleop console``, the real-time tests and the benchmarks use it; the command-line parts stay in
common/lab/commands."""
