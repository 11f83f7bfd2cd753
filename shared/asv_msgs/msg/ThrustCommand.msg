# A thrust command answering one state (/asv/command).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 CONTROLLER_SM_MPC=1
uint32 CONTROLLER_STSMC=2
uint32 CONTROLLER_MP_STSMC=3
uint32 CONTROLLER_LMPC=4
uint32 CONTROLLER_CMPC=5
uint32 CONTROLLER_MP_STSMC_QP=6
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # command number, from 0 at controller start
uint64 state_seq                # seq of the VesselState this answers
float64 t                       # plant time of that state (s)
uint32 controller_id            # CONTROLLER_*: the law that computed it
uint32 saturated                # 1 when a component was clipped to the thrust limits
float64[3] tau                  # body thrust after saturation [N, N, N m]
float64[3] tau_unsaturated      # body thrust before saturation [N, N, N m]
float64[3] error                # tracking error e = eta - eta_d [m, m, rad]
float64[3] sigma                # sliding variable sigma = de/dt + lambda e [m/s, m/s, rad/s]
float64[3] z                    # super-twisting integrator, estimates -disturbance [m/s^2, m/s^2, rad/s^2]
uint64 recv_ns                  # when the state arrived at the controller (monotonic)
uint64 publish_ns               # when the command was published (monotonic)
uint64 compute_ns               # time spent in the control law (ns)
uint64 publish_wall_ns          # when the command was published (wall clock)
uint64 settings_seq             # seq of the operator settings in force (0: as configured)
uint32 qp_status                # QP solve: 0 none (not a QP law), 1 solved, 2 almost solved, 3 iteration cap, 4 time budget, 5 infeasible, 6 failed, 7 unconstrained (no limits)
uint32 qp_iterations            # solver iterations of this step
uint64 qp_solve_ns              # solver wall time of this step (ns)
uint64 qp_fallbacks             # steps so far whose QP was not usable: the clipped unconstrained law answered
float64[3] eta_est              # pose the law acted on [x m, y m, psi rad]: the estimate (estimator on), else the measurement
float64[3] nu_est               # body velocity the law acted on [u m/s, v m/s, r rad/s]
