# The reference the controller tracked for one state (/asv/reference).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 KIND_PAPER=1
uint32 KIND_STATION=2
uint32 KIND_ROUTE=3
uint32 KIND_HOLD=4
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # seq of the VesselState it was computed for
float64 t                       # plant time (s)
float64[3] eta_d                # desired pose [x m, y m, psi rad]
float64[3] eta_d_dot            # its time derivative [m/s, m/s, rad/s]
float64[3] eta_d_ddot           # its second derivative [m/s^2, m/s^2, rad/s^2]
uint64 publish_ns               # when it was published (monotonic)
uint64 publish_wall_ns          # when it was published (wall clock)
uint32 kind                     # KIND_*: what is tracked
uint32 route_leg                # route leg flown, 0-based (route_legs when done; 0 unless a route is active)
uint32 route_legs               # legs in the route
uint32 route_done               # 1 when every waypoint was reached
float64 route_fraction          # fraction of the current leg's path covered by the reference
float64 route_cross_track_m     # vessel's signed distance from the leg's line (m, left positive)
