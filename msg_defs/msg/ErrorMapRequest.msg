# A request to the node's ~/compute_error_map service, as the node logs it: the request's fields
# and the call id that the ErrorMap answering it carries too.
uint32 call_id       # per-node call counter, from 1
float64 phi          # platform orientation [rad]
float64 resolution   # grid step [m]; 0 = node default
string method        # "corners", "edges", "auto", "exhaustive"; "" = node default
bool certify         # also certify the map's region at phi: bounds L <= max <= U over every pose of the workspace
float64 certify_gap  # relative gap (U - L) / L to reach when certifying; 0 = 0.01
