# Local maximum position and orientation errors of the platform at one commanded pose,
# caused by active-joint errors bounded by +-eps (Briot & Bonev method).
uint8 STATUS_OK=0           # errors computed
uint8 STATUS_UNREACHABLE=1  # pose outside the reachable set or beyond joint limits; errors NaN
uint8 STATUS_SINGULAR=2     # input-error box touches a singularity; errors NaN
uint8 STATUS_INVALID=3      # NaN/inf or malformed input; errors NaN
uint8 STATUS_NO_CONVERGENCE=4 # direct kinematics did not converge at some box point; errors NaN

std_msgs/Header header      # copied from the commanded pose (stamp, frame_id)
float64 x                   # nominal platform centre x [m]
float64 y                   # nominal platform centre y [m]
float64 phi                 # nominal platform orientation [rad]
float64 max_position_error      # local maximum of |(x, y) - (x0, y0)| over the box [m]
float64 max_orientation_error   # local maximum of |phi - phi0| over the box [rad]
uint8 status                # one of STATUS_*
string status_detail        # human-readable reason when status != STATUS_OK
string method               # method and reason, e.g. "auto: position=corners; orientation=edges(parallel wrenches 1-2)"
string position_method      # "corners", "edges", "edges_refined" (auto: the edge maxima) or "exhaustive": how max_position_error was obtained
string orientation_method   # same for max_orientation_error
float64[3] nominal_joints               # active-joint values at the nominal pose [rad or m per joint type]
float64[3] position_worst_joint_errors  # joint-error vector dq attaining max_position_error [rad or m]
float64[3] orientation_worst_joint_errors # joint-error vector dq attaining max_orientation_error [rad or m]
float64 min_singularity_measure # smallest normalised |det A| over the box corners [1], larger = farther from Type 2 singularity
float64 computation_time    # wall time spent on this pose [s]
