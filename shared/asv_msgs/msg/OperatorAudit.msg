# One operator request and its outcome (/asv/operator): the audit trail.
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 KIND_STATUS=0
uint32 KIND_MODE=1
uint32 KIND_LAW=2
uint32 KIND_REFERENCE_PAPER=3
uint32 KIND_REFERENCE_STATION=4
uint32 KIND_REFERENCE_ROUTE=5
uint32 KIND_GAINS=6
builtin_interfaces/Time stamp   # ack_wall_ns
uint64 seq                      # audit record number since the plant started
uint64 recv_ns                  # when the plant received the request (monotonic)
uint64 ack_ns                   # when the plant answered it (monotonic)
uint64 ack_wall_ns              # when the plant answered it (wall clock)
uint64 request_id               # the client's request number
uint64 settings_seq             # settings seq after the request
uint32 kind                     # KIND_* (2^32-1: not decodable)
uint32 accepted                 # 1 accepted, 0 refused
uint32 mode                     # plant mode after the request (Status MODE_*)
uint32 request_len              # bytes of request
string request                  # the request in the asv ctl grammar (routes summarised), at most 120 bytes
uint32 reason_len               # bytes of reason
string reason                   # why it was refused (empty when accepted), at most 120 bytes
