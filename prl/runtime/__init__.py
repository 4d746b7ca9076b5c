"""What every `prl` process does alike: `lifecycle` (logging, stop signals, dying with the supervisor, thread
priority, exit codes), `launch` (starting `prl` processes and waiting for them, for `prl up`, the benchmarks and the
tests), `processes` (a supervised process and the manager that restarts it), `router` (a zenoh router in this
process) and `console` (progress bars and the console on stderr). It imports no other prl package."""

PUBLIC = ("lifecycle", "launch", "processes", "router", "console")
