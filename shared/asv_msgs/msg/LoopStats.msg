# Timing of one daemon's loop since its previous report (/asv/loop_stats). All durations in ns.
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 SOURCE_PLANT=1
uint32 SOURCE_CONTROLLER=2
uint32 SOURCE_RECORDER=3
uint32 SOURCE_LAUNCHER=4
uint32 SOURCE_REPLAY=5
uint32 SOURCE_OPERATOR=6
builtin_interfaces/Time stamp   # stamp_wall_ns
uint64 seq                      # report number of this source
uint64 stamp_ns                 # end of the window (monotonic)
uint64 stamp_wall_ns            # end of the window (wall clock)
uint32 source                   # SOURCE_*
uint32 iterations               # loop iterations in the window
uint64 period_min_ns            # period between iterations: min, mean, max, p99
uint64 period_mean_ns
uint64 period_max_ns
uint64 period_p99_ns
uint64 exec_min_ns              # execution time of one iteration: min, mean, max, p99
uint64 exec_mean_ns
uint64 exec_max_ns
uint64 exec_p99_ns
uint64 wake_mean_ns             # wake latency behind the deadline (plant only): mean, max, p99
uint64 wake_max_ns
uint64 wake_p99_ns
uint64 deadline_misses          # total since the daemon started
uint64 overruns                 # total since the daemon started
