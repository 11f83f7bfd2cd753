# The plant's status (/asv/status, 10 Hz; also in every operator answer).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 MODE_AUTO=0
uint32 MODE_SAFE=1
uint32 MODE_DIVERGED=2
uint32 MODE_ESTOP=3
uint32 MODE_HOLD=4
uint32 REFERENCE_PAPER=1
uint32 REFERENCE_STATION=2
uint32 REFERENCE_ROUTE=3
uint32 REFERENCE_HOLD=4
builtin_interfaces/Time stamp   # stamp_wall_ns
uint64 seq                      # status number since the plant started
uint64 stamp_ns                 # when it was taken (monotonic)
uint64 stamp_wall_ns            # when it was taken (wall clock)
uint64 uptime_ns                # since the plant started
uint32 mode                     # MODE_*
uint32 command_law              # law id of the latest command (1 sm-mpc, 2 stsmc, 3 mp-stsmc, 4 lmpc; 0 none)
uint32 settings_law             # law id the settings ask for
uint32 reference_kind           # REFERENCE_*
uint64 settings_seq             # accepted settings changes so far
float64[3] lambda               # sliding-surface gain per axis (1/s)
float64[3] k1                   # super-twisting k1 of the settings' law (0 for laws without)
float64[3] k2                   # super-twisting k2 of the settings' law
float64 t_d_s                   # MPC prediction horizon (s)
float64 lmpc_q                  # lmpc position weight
float64 lmpc_qd                 # lmpc velocity weight
float64 lmpc_r_w                # lmpc input weight
uint64 controller_age_ns        # since the plant last received a command (2^64-1: never)
uint32 recorder_alive           # 1 while a recorder of the instance runs
uint32 last_fault_code          # Event CODE_* of the last fault (0: none)
uint64 last_fault_ns            # when it happened (monotonic)
uint64 deadline_misses          # plant deadline misses so far
uint32 tracked_kind             # REFERENCE_* the controller tracks (its latest reference; 0: none yet)
uint32 route_leg                # route leg flown (0-based; route_legs when done); 0 unless a route
uint32 route_legs               # legs of the route (0: no route)
uint32 route_done               # 1 when every waypoint was reached
float64 route_fraction          # fraction of the current leg's path covered (0 to 1)
float64 route_cross_track_m     # signed distance from the leg's line (m, positive to the left)
