# Something worth knowing happened (/asv/events).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 SOURCE_PLANT=1
uint32 SOURCE_CONTROLLER=2
uint32 SOURCE_RECORDER=3
uint32 SOURCE_LAUNCHER=4
uint32 SOURCE_REPLAY=5
uint32 SOURCE_OPERATOR=6
uint32 SEVERITY_INFO=0
uint32 SEVERITY_WARNING=1
uint32 SEVERITY_ERROR=2
uint32 CODE_STARTED=1
uint32 CODE_STOPPED=2
uint32 CODE_SAFE_STATE_ENTERED=10
uint32 CODE_SAFE_STATE_LEFT=11
uint32 CODE_COMMAND_REJECTED=12
uint32 CODE_DIVERGED=13
uint32 CODE_STATE_REJECTED=14
uint32 CODE_PLANT_SILENT=20
uint32 CODE_PLANT_RESUMED=21
uint32 CODE_PLANT_RESTARTED=22
uint32 CODE_MESSAGE_LOSS=30
uint32 CODE_REALTIME_SETUP=40
uint32 CODE_OPERATOR_ACCEPTED=50
uint32 CODE_OPERATOR_REFUSED=51
uint32 CODE_OPERATOR_MODE=52
uint32 CODE_QP_FALLBACK=60
uint32 CODE_LOW_DISK=70
uint32 CODE_WRITE_FAILED=71
uint32 CODE_WRITE_RESUMED=72
builtin_interfaces/Time stamp   # stamp_wall_ns
uint64 seq                      # event number of this source
uint64 stamp_ns                 # when it happened (monotonic)
uint64 stamp_wall_ns            # when it happened (wall clock)
uint32 source                   # SOURCE_*
uint32 severity                 # SEVERITY_*
uint32 code                     # CODE_*
uint32 text_len                 # bytes of text
string text                     # UTF-8, at most 120 bytes
