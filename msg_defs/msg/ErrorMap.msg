# An error map over a robot's workspace at one orientation: the answer of the node's
# ~/compute_error_map service, as logged and as published (latched) on ~/error_map.
# The fields after call_id are those of ComputeErrorMap's response, with the same meaning.
std_msgs/Header header       # stamp: when the map was answered; frame_id: the node's map_frame_id
uint32 call_id               # the ErrorMapRequest this answers (0 when published on its own)
bool success                 # false when the request was refused (message says why)
string message               # human-readable summary or error
string robot                 # design name
float64 phi                  # orientation used [rad]
string method                # method used
float64 origin_x             # x of grid cell (0, 0) centre [m]
float64 origin_y             # y of grid cell (0, 0) centre [m]
float64 resolution           # grid step [m]
uint32 width                 # number of columns (x) [cells]
uint32 height                # number of rows (y) [cells]
float64[] max_position_error     # row-major (index = row * width + col), NaN where no valid result [m]
float64[] max_orientation_error  # row-major, NaN where no valid result [rad]
uint8[] status               # row-major per-cell status: PoseError.STATUS_* values, 255 = outside the workspace
uint32 n_poses               # grid points inside the workspace [count]
uint32 n_ok                  # cells with STATUS_OK [count]
uint32 n_unreachable         # cells with STATUS_UNREACHABLE [count]
uint32 n_singular            # cells with STATUS_SINGULAR [count]
uint32 n_invalid             # cells with STATUS_INVALID [count]
uint32 n_no_convergence      # cells with STATUS_NO_CONVERGENCE [count]
float64 min_position_error   # over OK cells [m]
float64 max_position_error_value  # over OK cells [m]
float64 mean_position_error  # over OK cells [m]
float64 min_orientation_error    # over OK cells [rad]
float64 max_orientation_error_value  # over OK cells [rad]
float64 mean_orientation_error   # over OK cells [rad]
float64 computation_time     # wall time [s]
float64 certified_position_upper     # certified upper bound U of the position error over the workspace at phi [m]; NaN unless certify
float64 certified_orientation_upper  # certified upper bound U of the orientation error [rad]; NaN unless certify
float64 certified_position_lower     # largest position error attained at a pose of the region (L <= U) [m]; NaN unless certify
float64 certified_orientation_lower  # largest orientation error attained (L <= U) [rad]; NaN unless certify
float64 certified_flagged_fraction   # area fraction of the workspace left out of the bound (flagged cells) [1]; NaN unless certify
string certify_status        # "gap reached", "gap not reached" or "budget spent" (+ flagged cells); "" unless certify
