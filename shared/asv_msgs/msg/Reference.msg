# The reference the controller tracked for one state (/asv/reference).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # seq of the VesselState it was computed for
float64 t                       # plant time (s)
float64[3] eta_d                # desired pose [x m, y m, psi rad]
float64[3] eta_d_dot            # its time derivative [m/s, m/s, rad/s]
float64[3] eta_d_ddot           # its second derivative [m/s^2, m/s^2, rad/s^2]
uint64 publish_ns               # when it was published (monotonic)
uint64 publish_wall_ns          # when it was published (wall clock)
