# Optional override: real-time scheduling for the loops (master, slave, relay) and the router on a kernel with
# RT group scheduling (CONFIG_RT_GROUP_SCHED: cgroup v1 with /sys/fs/cgroup/cpu/cpu.rt_runtime_us), or on an
# engine that may not raise rlimits (docker-compose.rt.yml then fails: "error setting rlimit type 14").
#
#   dockerd ... --cpu-rt-runtime=950000      the engine's share of each second for real-time threads (the
#                                            containers' budgets below add up to it at most; the kernel's own
#                                            default for all real-time threads, 95 %)
#   docker-compose -f docker-compose.yml -f docker-compose.rt-group.yml up -d
#
# These four services run as root in their containers with CAP_SYS_NICE added (the default capability set has
# no SYS_NICE; a capability added does not reach a non-root user), so that they may take SCHED_FIFO whatever
# the rlimits. With RT group scheduling a container's real-time threads run only within its budget
# (cpu_rt_runtime, microseconds of each second per CPU; 0 by default: SCHED_FIFO refused): the budget bounds
# what a runaway real-time thread can take from the other containers. A container that uses up its budget is
# throttled for the rest of the second: every real-time thread of it stops. So each budget is the service's own
# real-time need with a margin: the router forwards every stream and needs the most (with too small a budget
# its threads stopped for the rest of each second, and the slave rested on its watchdog for want of commands).
# The budget holds on each CPU: a service whose threads run mostly on one CPU needs it for its whole CPU time
# there. The slave and the master, at 190 000 and 185 000, were stopped for up to 140 ms at the end of each
# second on a loaded host (their gaps all ending at one instant of the second; the slave's drive faulted on them).
# Each process reports what it got in its timing (sched_fifo, in the logs). The latch file the slave writes as
# root in the volume `runs` is root's: a slave started later without this override cannot write it and stays
# stopped, saying so (docs/deployment.md).

x-rt: &rt
  user: root
  cap_add: [SYS_NICE]

services:
  router:
    <<: *rt
    cpu_rt_runtime: 245000
  netem:
    <<: *rt
    cpu_rt_runtime: 215000
  slave:
    <<: *rt
    cpu_rt_runtime: 260000
  master:
    <<: *rt
    cpu_rt_runtime: 230000
