# Default parameters of the parerr node:
#   parerr_node --ros-args --params-file config/parerr.yaml
# Units are SI: m and rad.
parerr:
  ros__parameters:
    robot: paper-3prr              # built-in design (parerr robots) or path of a design YAML
    method: auto                   # corners | edges | auto | exhaustive
    edge_points: 21                # points per box edge, corners included (paper: 20 intervals)
    pose_topic: commanded_pose     # relative name: remap with -r commanded_pose:=/stage/cmd
    pose_type: PoseStamped         # PoseStamped (yaw from quaternion) or Pose2D
    joint_state_topic: ""          # sensor_msgs/JointState readings, answered on ~/joint_pose_error; "" = off
    joint_names: [joint1, joint2, joint3]  # the actuated joints' names in those messages, in leg order
    mcap_path: ""                  # MCAP log to write, e.g. out/parerr.mcap; "" = no log
    mcap_compression: ""           # chunk compression of that log: "" or none (rosbag2's default), zstd
    map_resolution: 0.005          # default grid step of ~/compute_error_map [m]
    qos_depth: 1000                # pose subscription / pose_error queue depth (1 s at 1 kHz)
    position_error_limit: 0.0      # WARN on /diagnostics above this [m]; 0 = off
    orientation_error_limit: 0.0   # WARN on /diagnostics above this [rad]; 0 = off
    diagnostics_period: 1.0        # /diagnostics summary period [s]
    map_frame_id: stage            # frame_id of the latched error-map images
