# The plant's state at the end of a tick (/asv/state).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 MODE_AUTO=0
uint32 MODE_SAFE=1
uint32 MODE_DIVERGED=2
uint32 MODE_ESTOP=3
uint32 MODE_HOLD=4
uint32 MEAS_POSITION=1           # meas_fresh bit: eta_meas x, y sampled at this tick
uint32 MEAS_HEADING=2            # meas_fresh bit: eta_meas psi sampled at this tick
uint32 MEAS_VELOCITY=4           # meas_fresh bit: nu_meas sampled at this tick
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # tick number, from 0 at plant start
float64 t                       # plant time (s)
float64[3] eta                  # earth-fixed pose [x m, y m, psi rad]
float64[3] nu                   # body velocity [u m/s, v m/s, r rad/s]
float64[3] tau_applied          # body thrust over the step that ended at t, after saturation [N, N, N m]
float64[3] tau_disturbance      # simulated body disturbance force at t [N, N, N m]
uint64 cmd_seq                  # seq of the command in effect (2^64-1 before the first)
uint32 mode                     # MODE_*
uint32 deadline_misses          # commands that had not arrived by the next tick, so far
uint64 tick_target_ns           # when the tick was due (monotonic)
uint64 tick_wake_ns             # when the plant woke for it (monotonic)
uint64 publish_ns               # when the state was published (monotonic)
uint64 publish_wall_ns          # when the state was published (wall clock)
float64[3] eta_meas             # measured pose [x m, y m, psi rad]: truth + bias + noise, held between samples (sensors off: eta)
float64[3] nu_meas              # measured body velocity [u m/s, v m/s, r rad/s] (sensors off: nu)
uint32 meas_fresh               # MEAS_* bits of the channels sampled at this tick (sensors off: all, 7)
uint32 sensors_enabled          # 1 when the sensor model is on, 0 when the measurements are the truth
