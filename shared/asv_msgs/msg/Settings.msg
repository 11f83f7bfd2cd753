# The controller's operator settings (/asv/settings): law, gains and reference, published by the
# plant's operator server at start and after every accepted change (history 1).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 REFERENCE_CONFIGURED=0
uint32 REFERENCE_PAPER=1
uint32 REFERENCE_STATION=2
uint32 REFERENCE_ROUTE=3
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # accepted settings changes so far (0: as configured)
uint64 publish_ns               # when it was published (monotonic)
uint64 publish_wall_ns          # when it was published (wall clock)
uint32 law                      # law id (1 sm-mpc, 2 stsmc, 3 mp-stsmc, 4 lmpc)
uint32 reference_kind           # REFERENCE_* asked for (CONFIGURED: the config's reference)
float64[3] lambda               # sliding-surface gain per axis (1/s)
float64 t_d_s                   # MPC prediction horizon (s)
float64[3] stsmc_k1             # stsmc super-twisting k1 per axis
float64[3] stsmc_k2             # stsmc super-twisting k2 per axis
float64[3] mp_stsmc_k1          # mp-stsmc super-twisting k1 per axis
float64[3] mp_stsmc_k2          # mp-stsmc super-twisting k2 per axis
float64 lmpc_q                  # lmpc position weight
float64 lmpc_qd                 # lmpc velocity weight
float64 lmpc_r_w                # lmpc input weight
float64[3] eta_d                # station pose [x m, y m, psi rad] (REFERENCE_STATION)
uint32 route_len                # waypoints in the route (REFERENCE_ROUTE; at most 64)
float64 route_arrival_radius_m  # arrival radius (m)
float64[256] route_points       # 64 x [x m, y m, psi rad, speed m/s], the first route_len used, the rest 0
